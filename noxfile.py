"""Sessions for COD: one per package concern, driven by a list, plus lint.

    nox -s tests eval_standalone example_plugin lint     # what CI runs
    nox -s slow                                          # end-to-end and overfitting tests

Every install goes through ``constraints.txt`` so that torch stays the CPU 2.13.0 wheel.
"""

from __future__ import annotations

import nox

nox.options.default_venv_backend = "venv"
nox.options.reuse_existing_virtualenvs = False
nox.options.sessions = ["tests", "eval_standalone", "example_plugin", "lint"]

CONSTRAINTS = ("-c", "constraints.txt")
#: The packages in dependency order; every session installs a prefix of this list.
PACKAGES = ["cod-eval[plot]", "cod-core", "cod-datasets", "cod-detectors[spconv]"]
TEST_REQUIREMENTS = ("-r", "tests/requirements.txt")


def _install_all(session: nox.Session) -> None:
    editable = [arg for package in PACKAGES for arg in ("-e", f"./{package}")]
    session.install(*CONSTRAINTS, *TEST_REQUIREMENTS, *editable)


@nox.session
def tests(session: nox.Session) -> None:
    """All packages installed editable; the default (fast) pytest suite."""
    _install_all(session)
    session.run("pytest", "-q", *session.posargs)


@nox.session
def slow(session: nox.Session) -> None:
    """The slow suite: end-to-end runs and overfitting tests (minutes on two cores)."""
    _install_all(session)
    session.run("pytest", "-q", "-m", "slow", *session.posargs)


@nox.session
def eval_standalone(session: nox.Session) -> None:
    """A fresh venv with only cod-eval: torch must not be importable, the eval tests must pass."""
    session.install(*CONSTRAINTS, *TEST_REQUIREMENTS, "./cod-eval")
    session.run(
        "python",
        "-c",
        "import importlib.util, sys; import cod_eval; "
        "sys.exit('torch is importable in the cod-eval-only venv' if importlib.util.find_spec('torch') else 0)",
    )
    session.run("cod-eval", "--help", silent=True)
    session.run("pytest", "-q", "tests/eval", *session.posargs)


@nox.session
def example_plugin(session: nox.Session) -> None:
    """Install the example third-party plugin; `cod plugins` and `cod detectors` must list it, and
    the detector conformance suite must pass for it (a plugin gets that suite for free)."""
    session.install(
        *CONSTRAINTS,
        *TEST_REQUIREMENTS,
        "./cod-eval",
        "./cod-core",
        "./examples/cod-plugin-example",
    )
    session.run(
        "python",
        "-c",
        "import json, subprocess; "
        "plugins = json.loads(subprocess.check_output(['cod', 'plugins', '--json'])); "
        "detectors = json.loads(subprocess.check_output(['cod', 'detectors', '--json'])); "
        "assert any(p['distribution'] == 'cod-plugin-example' and not p['error'] for p in plugins), plugins; "
        "assert any(d['name'] == 'bev-cluster' for d in detectors), detectors; "
        "print('example plugin listed by cod plugins and cod detectors')",
    )
    session.run("pytest", "-q", "tests/detectors/test_conformance.py", "-k", "bev-cluster")


@nox.session
def lint(session: nox.Session) -> None:
    """ruff check and ruff format --check over the whole repository."""
    session.install("ruff")
    session.run("ruff", "check", ".")
    session.run("ruff", "format", "--check", ".")
