"""Sessions for COD: one per package concern, driven by a list, plus lint.

    nox -s tests eval_standalone example_plugin lint     # what CI runs
    nox -s slow                                          # end-to-end and overfitting tests

CI gates learning: ``tests`` also runs three of the slow overfit tests (one anchor detector,
one centre detector, RT-DETR; marked ``learning_gate``, which ``nox -s learning_gate`` runs
alone), so a change that stops the models from learning fails CI, not only the slow suite.
``tests`` sets ``COD_REQUIRE_SPCONV=1``: the spconv reference tests fail instead of skipping
when spconv is missing.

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
#: pytest-xdist: the suite on two worker processes, one torch thread each (the 2-core CI machine;
#: tests are independent processes' work, so two workers nearly halve the wall time)
XDIST = ("-n", "2", "--dist", "worksteal")
#: one BLAS/OpenMP thread per worker, as torch's (tests/conftest.py): more only contend on 2 cores
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: The overfit tests CI runs (marked ``learning_gate``), the cheapest honest ones of their kind: each
#: trains a tiny preset on 8 frames (toy frames hold 49 moderate cars, enough for R40 AP 100) or
#: 8 rendered images and asserts AP >= 90: PointPillars (80 steps) and PillarNet (300 steps, on
#: toy frames with sparser ground clutter) on toy frames, RT-DETR. On the 2.0 GHz CI cores the
#: PillarNet gate took 583 s alone with the full clutter and 400 steps, most of the suite's time.
LEARNING_GATE_MARKER = "learning_gate"


def _install_all(session: nox.Session) -> None:
    editable = [arg for package in PACKAGES for arg in ("-e", f"./{package}")]
    session.install(*CONSTRAINTS, *TEST_REQUIREMENTS, *editable)


@nox.session
def tests(session: nox.Session) -> None:
    """All packages installed editable; the default (fast) pytest suite plus the learning gate
    (one environment, one pool of two workers), spconv required."""
    _install_all(session)
    session.run(
        "pytest", "-q", *XDIST, "-m", f"not slow or {LEARNING_GATE_MARKER}", *session.posargs,
        env={**ONE_THREAD, "COD_REQUIRE_SPCONV": "1"},
    )  # fmt: skip


@nox.session
def learning_gate(session: nox.Session) -> None:
    """Only the learning gate: one anchor detector, one centre detector and RT-DETR must overfit
    (the tests marked ``learning_gate``; ``tests`` runs them too)."""
    editable = [arg for package in PACKAGES for arg in ("-e", f"./{package.split('[')[0]}")]
    session.install(*CONSTRAINTS, *TEST_REQUIREMENTS, *editable)  # spconv is not needed here
    session.run(
        "pytest", "-q", *XDIST, "-m", LEARNING_GATE_MARKER, *session.posargs, env=ONE_THREAD
    )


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
    """Install the example third-party plugin; `cod plugins` and `cod detectors` must list it, the
    detector and fusion conformance suites must pass for it (a plugin gets them for free), and
    `cod run` must run it by name (cod-datasets for the synthetic data; no built-in detector)."""
    session.install(
        *CONSTRAINTS,
        *TEST_REQUIREMENTS,
        "./cod-eval[plot]",
        "./cod-core",
        "./cod-datasets",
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
    session.run(
        "pytest",
        "-q",
        "tests/detectors/test_conformance.py",
        "tests/fusion/test_conformance.py",
        "-k",
        "bev-cluster",
    )
    session.run("pytest", "-q", "tests/run/test_run_plugin.py", env=ONE_THREAD)


@nox.session
def lint(session: nox.Session) -> None:
    """ruff check and ruff format --check over the whole repository."""
    session.install("ruff")
    session.run("ruff", "check", ".")
    session.run("ruff", "format", "--check", ".")
