"""``python -m cod_core.engine.train ...`` (what ``torchrun`` and ``cod train --devices N`` run):
the ``cod train`` command with the same options, e.g.::

    torchrun --nproc-per-node 8 -m cod_core.engine.train --preset kitti --dataset kitti \\
        --data-root /path/to/KITTI --out runs/kitti
"""

from __future__ import annotations

from cod_core.cli.train import train_command

if __name__ == "__main__":
    train_command(prog_name="cod train")
