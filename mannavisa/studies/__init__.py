"""The experiments run on the emulator (``mannavisa study ...``):

    bandwidth.py  throughput sweeps of any config key (study bandwidth)
    paper.py      every figure the paper states, measured (study paper):
                  calibrations, predictions with their bands, consistency
                  checks; both readings of the paper's machine
    validate.py   held-out prediction of the paper's figures (study validate)
    assumptions.py the study's own assumptions (test scene, nodes, display,
                  frame time), registered like the constants
    constants.py  every model constant's provenance (study constants)
    sensitivity.py the assumed constants' ranges against the figures
                  (study sensitivity)
    bands.py      the priors and ranges as study points; bands, Wilson
    accuracy.py   shading methods: cost model, error against Phong,
                  Figure 7, envelopes (study accuracy)
    metrics.py    image metrics (PSNR, FLIP, highlight displacement)
    charts.py     the studies' charts
    pool.py       study points in a process pool
"""
