"""Flying a scenario: the co-simulation's processes started, supervised and stopped
(:mod:`.runner`), its progress bar, and the in-process closed loop without MAVLink."""
