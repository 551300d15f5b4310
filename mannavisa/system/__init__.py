"""The system: MANNA, the network model and VISA composed into one model
of the machine, and the executor that runs it on OS processes.

    model.py     the system model (no processes): a frame role by role
                 (MANNA nodes, network and setup processors, VISA units,
                 collect) and the run's totals and stats
    records.py   the model's frame records, with named fields
    units.py     the VISAs of a run, assembling a view from them (tiles,
                 depth) and depth compositing over the crossbar
    run.py       the executor (``mannavisa run``): roles on ranks, bytes
                 between them, the images written; any MPI launcher
    protocol.py  the message schema: every envelope kind and its checks
    frames.py    the scene of a run, its views, output names, composites
                 (anaglyph, panorama)
    alone.py     the model's frame timed as the VISA alone (model.VISA_ALONE:
                 no MANNA, network, setup or compositing time)
    driver.py    ``mannavisa render`` (the model, VISA alone) and the
                 studies' single-process frame driver
    trace.py     the virtual timeline (trace.json) and the split of a
                 frame's time by resource
    checkpoint.py  checkpoints of a run and --resume (state by role, any
                 process count)
"""
