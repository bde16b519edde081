"""The benchmarks of ``formation bench``: one module per section, installed with the package.

Every section module has ``run(quick) -> dict`` (its numbers, JSON data) and
``markdown(result) -> str | None`` (its part of the report); the four that also run on
their own (``render_bench``, ``figures_bench``, ``reset_bench``, ``vmas_compare``:
``python -m training.benchmarks.render_bench ...``) have ``target_rows(result)`` and a
``main`` as well.
:mod:`training.benchmarks.common` holds the timing helpers and the machine record,
:mod:`training.benchmarks.report` the headline numbers, the targets and the markdown of a
whole run; ``training/bench.py`` is the command line that runs the sections.

Beside the sections, measurements that are not part of ``formation bench`` and run only on
their own (``python -m training.benchmarks.<name> --help``): ``profile_step`` (cProfile of
``FormationSim.step``, then the per-piece timing), ``kernel_vs_numpy`` (the physics block
alone on both paths, and their difference; its blocks are
:mod:`training.benchmarks.physics_blocks`, which ``tests/env/test_kernels.py`` checks
against each other), ``sense_kernel`` (sensing alone on both paths), ``torchrl_compare``
(the TorchRL routes, the ``integrations`` extra), ``reference_rates`` and
``reference_command_noise`` (the reference-shaping measurements of docs/paper_mapping.md).

They live inside ``training`` (not in a top-level ``benchmarks`` package) because they
measure training's own code (figures, evaluation, PPO) and so sit above it in the
dependency order, and because a top-level package of that common name would be installed
beside other distributions' folders of the same name.
"""
