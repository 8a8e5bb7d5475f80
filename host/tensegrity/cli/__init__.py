"""The `tensegrity` command (main.py dispatches to one module per command group).

args.py       argument types: each error one line, what was wrong and what is allowed
output.py     numbers, messages, the progress bar
signals.py    Ctrl-C and SIGTERM as KeyboardInterrupt; the numerics imported with Ctrl-C held
learn.py, drive.py, monitor.py, flash.py, sim.py, experiment.py, report.py, protocol.py,
qik.py, journal.py: a command group each, its parser and what runs it

The entry point is tensegrity.__main__:run, which calls main.main; this package's __init__
imports nothing, so that no arrow points back up into it.
"""
