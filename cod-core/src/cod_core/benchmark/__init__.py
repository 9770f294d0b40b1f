"""The consistency benchmark behind ``cod run``: stages over a run directory, the paper's tables,
the claims with PASS / FAIL, precision–recall plots and a gallery.

- :mod:`~cod_core.benchmark.plan` — :class:`RunSettings` (the command line), :func:`make_plan`
  (trainings, predictions and the step budget of a run).
- :mod:`~cod_core.benchmark.stages` — :class:`BenchmarkRun` ``(plan=, root=, resume=).run()``:
  data → train → predict → evaluate → report, each skipped when its marker exists
  (:mod:`~cod_core.benchmark.run_directory`).
- :mod:`~cod_core.benchmark.synthetic_cache` — the synthetic set generated once into the cache.
- :mod:`~cod_core.benchmark.processes`, :mod:`~cod_core.benchmark.jobs` — trainings and
  predictions in spawned child processes, two side by side on a CPU, one thread each.
- :mod:`~cod_core.benchmark.scoring`, :mod:`~cod_core.benchmark.tables`
  (:mod:`~cod_core.benchmark.table_cells`: a cell's number, or n/a),
  :mod:`~cod_core.benchmark.claims`, :mod:`~cod_core.benchmark.report`,
  :mod:`~cod_core.benchmark.plots`, :mod:`~cod_core.benchmark.gallery` — cod-eval scores, the
  tables, the verdicts, ``report.md``/``report.json``, PR curves and pictures.
"""

from cod_core.benchmark.plan import RunPlan, RunSettings, make_plan
from cod_core.benchmark.stages import BenchmarkRun

__all__ = ["BenchmarkRun", "RunPlan", "RunSettings", "make_plan"]
