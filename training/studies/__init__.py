"""Studies of the reference controller: the reference-controller study (``formation
study``), the sensitivity map, the calibration of the baseline rungs (with its budgeted
search) and the generalisation of policies to other tasks and variations.
"""
