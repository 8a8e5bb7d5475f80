# Runs the test_* functions of the modules named on the command line, under MicroPython.
# Prints one line per test: PASS name, or FAIL name: the exception; exits 1 if any failed.
import sys

failed = 0
for name in sys.argv[1:]:
    mod = __import__(name)
    for attr in sorted(dir(mod)):
        if not attr.startswith("test_"):
            continue
        try:
            getattr(mod, attr)()
            print("PASS", name + "." + attr)
        except Exception as e:  # report every failure, keep going
            failed += 1
            print("FAIL", name + "." + attr + ":", type(e).__name__, e)
sys.exit(1 if failed else 0)
