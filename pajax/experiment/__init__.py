"""pajax.experiment: the experiment layer, from a sweep point to its record and its table.

The last step of the data flow (task -> belief -> score -> search -> experiment): it imports
the tasks, the search and the sweep, and nothing below imports it.

* :mod:`~pajax.experiment.registry`: the task and planner registries (a spec's task and
  planner dicts -> a problem and a planner config or policy);
* :mod:`~pajax.experiment.sensor_config`, :mod:`~pajax.experiment.wildfire_config`,
  :mod:`~pajax.experiment.tiger_config`: each task's experiment settings and presets, each
  with its source; :mod:`~pajax.experiment.learn_config`: the score-training configs;
* :mod:`~pajax.experiment.runner`: the sweep runner of every task (``run``,
  ``run_first_step``, ``run_depth``, ``run_agreement``, ``validate``, ``estimate``);
* :mod:`~pajax.experiment.depth`, :mod:`~pajax.experiment.diagnostics`: what the depth and
  agreement runners measure of a search tree;
* :mod:`~pajax.experiment.report`: records -> the paper's tables.

The scripts that use it (Tables 1 and 2, the figures, the benchmarks, the regression panel,
training) are in ``experiments/``. Nothing is imported here, so ``import pajax.experiment``
costs nothing until a module is.
"""
