# Runs first at every reset. The motor pins are not touched here: main.py configures them
# with zero duty before anything else, so the motors start stopped.
