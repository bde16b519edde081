"""Ready-made bindings of the envs to third-party libraries, one module each, imported only
on request (each needs its library; nothing here is imported by ``formation_env``):

- :mod:`formation_env.integrations.benchmarl`: every named task of :mod:`formation_env.tasks`
  as a BenchMARL task (``FormationTask.FAULTS_HEAVY.get_from_yaml()``), on the native
  batched TorchRL env; needs ``benchmarl`` (``pip install "formation-env[benchmarl]"``).
"""
