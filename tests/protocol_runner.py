"""A stand-in for ``services.runner`` that speaks only its protocol with the supervisor (``ready``,
``live``, ``take-over``) and runs no service: the supervisor's logic tested with real processes, fast.
It sets its niceness as the runner does, with the runner's own function.
CHORUS_TEST_STANDBY_EXIT=N makes a standby exit with code N before it is ready; a live one exits with
code 0 once the file CHORUS_TEST_DONE names exists."""

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from services.priority import apply_niceness  # noqa: E402

parser = argparse.ArgumentParser()
parser.add_argument("manifest")
parser.add_argument("name")
parser.add_argument("--host")
parser.add_argument("--parent-pid", type=int)
parser.add_argument("--status-fd", type=int)
parser.add_argument("--standby", action="store_true")
parser.add_argument("--niceness", type=int)
args = parser.parse_args()
if args.niceness is not None:
    apply_niceness(args.niceness)
if args.standby and "CHORUS_TEST_STANDBY_EXIT" in os.environ:
    sys.exit(int(os.environ["CHORUS_TEST_STANDBY_EXIT"]))
os.write(args.status_fd, b"ready\n")
if args.standby and sys.stdin.readline().strip() != "take-over":
    sys.exit(0)
os.write(args.status_fd, b"live\n")
print(f"{args.name} live as pid {os.getpid()}", flush=True)
done = os.environ.get("CHORUS_TEST_DONE")
while os.getppid() == args.parent_pid:
    if done is not None and os.path.exists(done):
        sys.exit(0)
    time.sleep(0.05)
