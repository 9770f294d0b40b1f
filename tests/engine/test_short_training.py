"""The short training check lives in cod_core (engine), with cod_detectors.overfit re-exporting it."""

from __future__ import annotations

import subprocess
import sys


def test_short_training_is_core_code_and_reexported_by_the_detectors() -> None:
    import cod_core.engine.short_training as short
    import cod_detectors.overfit as overfit

    for name in ("train_steps", "kitti_ap", "predict_frames", "recalibrate_batchnorm"):
        assert getattr(overfit, name) is getattr(short, name), name
    probe = (
        "import sys, cod_core.engine.short_training; "
        "sys.exit(3 if any(m.startswith('cod_detectors') for m in sys.modules) else 0)"
    )
    assert subprocess.run([sys.executable, "-c", probe]).returncode == 0
