"""The system integration: MANNA, the network model and VISA put together
into runs.

    frames.py    the per-frame stages every run shares (the scene of a run,
                 its reflectance maps, a channel's VISA frame, output files)
    driver.py    the single-process frame driver (``mannavisa render``, the
                 studies)
    run.py       the distributed emulation over the modeled crossbar
                 (``mannavisa run``), on any number of OS processes
    protocol.py  the message kinds MANNA nodes and run ranks exchange
    checkpoint.py  checkpoints of a run and --resume (state by role, any
                 process count)
"""
