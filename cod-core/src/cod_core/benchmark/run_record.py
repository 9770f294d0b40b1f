"""``run.json``: the plan a run folder was made with, and the refusal of a folder made with
another one (settings, budget, recipe, or the split lists of ``--data-root``)."""

from __future__ import annotations

import json
from dataclasses import MISSING, fields
from pathlib import Path

from cod_core.benchmark.plan import RunPlan, RunSettings
from cod_core.benchmark.run_data import SPLIT_LISTS, split_lists_digest
from cod_core.benchmark.run_directory import atomic_write_json
from cod_core.errors import CodInputError

__all__ = ["SETTING_DEFAULTS", "SettingsMismatchError", "check_run_record"]

#: a setting added after a run was made reads as its default (what the run used)
SETTING_DEFAULTS = {f.name: f.default for f in fields(RunSettings) if f.default is not MISSING}


class SettingsMismatchError(CodInputError):
    """``--out`` holds a run made with other settings."""


def check_run_record(path: Path, plan: RunPlan) -> None:
    """Write ``plan`` to ``path`` (``run.json``), or check the plan recorded there."""
    wanted = plan.to_dict()
    if plan.settings.data_root is not None:
        wanted["data_lists"] = split_lists_digest(Path(plan.settings.data_root))
    if path.is_file():
        try:
            found = json.loads(path.read_text(encoding="utf-8"))
        except ValueError:
            raise SettingsMismatchError(
                "is not readable JSON; use another --out", path=path
            ) from None
        found_settings = {**SETTING_DEFAULTS, **found.get("settings", {})}
        if found_settings != wanted["settings"]:
            diff = sorted(
                k for k in wanted["settings"] if found_settings.get(k) != wanted["settings"][k]
            )
            raise SettingsMismatchError(
                f"holds a run with other settings ({', '.join(diff)} "
                f"{'differs' if len(diff) == 1 else 'differ'}); use another --out",
                path=path,
            )
        if found.get("budget") != wanted["budget"]:
            # the same options, another default budget (e.g. a detector's TINY_EPOCHS)
            steps = (found.get("budget") or {}).get("cod_steps", "?")
            raise SettingsMismatchError(
                f"holds a run with another budget ({steps} steps per model, this version's "
                f"default is {wanted['budget']['cod_steps']}); use another --out",
                path=path,
            )
        # a user root whose split lists changed (cod data split --force) since the run was
        # made: its stages would score other frames with models trained on the old split
        if "data_lists" in found and found["data_lists"] != wanted.get("data_lists"):
            raise SettingsMismatchError(
                "was made with other split lists of --data-root (they changed since: "
                f"{', '.join(SPLIT_LISTS)}); use another --out",
                path=path,
            )
        # a run.json from before recipes existed was trained with the engine's defaults
        found_recipe = found.get("recipe", {})
        if found_recipe != wanted["recipe"]:
            raise SettingsMismatchError(
                f"holds a run trained with another recipe ({found_recipe or 'the engine defaults'}"
                f", not {wanted['recipe'] or 'the engine defaults'}); use another --out",
                path=path,
            )
        return
    atomic_write_json(path, wanted)
