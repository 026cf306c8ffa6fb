"""A service stand-in for the supervisor tests: exits with status 3 (CRASHER_STATUS) at once,
after logging CRASHER_ERROR as a runner's logfmt error record when given, unless the file
named by CRASHER_STAY exists, then runs until SIGTERM (exit 0)."""
import os
import signal
import sys
import time

if __name__ == "__main__":
    stay = os.environ.get("CRASHER_STAY", "")
    if not (stay and os.path.exists(stay)):
        if os.environ.get("CRASHER_ERROR"):
            print('ts=now level=info service=crasher msg="started"', file=sys.stderr)
            print(f'ts=now level=error service=crasher msg="{os.environ["CRASHER_ERROR"]}"', file=sys.stderr)
            print('ts=now level=info service=crasher msg="stopped"', file=sys.stderr)
        sys.exit(int(os.environ.get("CRASHER_STATUS", "3")))
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    while True:
        time.sleep(0.1)
