"""A service stand-in for the supervisor tests: exits with status 3 at once, unless the file
named by CRASHER_STAY exists, then runs until SIGTERM (exit 0)."""
import os
import signal
import sys
import time

if __name__ == "__main__":
    stay = os.environ.get("CRASHER_STAY", "")
    if not (stay and os.path.exists(stay)):
        sys.exit(3)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    while True:
        time.sleep(0.1)
