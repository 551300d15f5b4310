"""The experiments run on the emulator (``mannavisa study ...``):

    bandwidth.py  throughput sweeps of any config key (study bandwidth)
    paper.py      every figure the paper states, measured (study paper):
                  calibrations and predictions with their bands
    constants.py  every model constant's provenance (study constants)
    sensitivity.py the assumed constants' ranges against the figures
                  (study sensitivity)
    bands.py      the ranges as study points; bands
    accuracy.py   shading methods: cost model, error against Phong,
                  Figure 7, envelopes (study accuracy)
    metrics.py    image metrics (PSNR, FLIP, highlight displacement)
    charts.py     the studies' charts
    pool.py       study points in a process pool
"""
