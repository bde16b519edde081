"""The task suite of the learning study (``python -m training.suite``): the plan of
configurations and seeds, the baseline ladder and its privileged planner (the ceiling),
the BenchMARL configurations, evaluation on the validation and test splits, shipping
and the tables of docs/results.md.
"""
