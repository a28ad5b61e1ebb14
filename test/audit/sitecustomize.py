"""Loaded by every Python process of a privacy test (PYTHONPATH): records its start and network calls.

Appends one line per socket connect and name lookup to $DPTRACKER_AUDIT_LOG: the event and its
address, so the test can tell loopback from anything else."""
import os
import sys

_LOG = os.environ.get("DPTRACKER_AUDIT_LOG")


def _record(event, args):
    if event in ("socket.connect", "socket.getaddrinfo", "socket.sendto") and _LOG:
        address = args[1] if event != "socket.getaddrinfo" else args[:2]
        with open(_LOG, "a") as log:
            log.write(f"{os.getpid()} {event} {address!r}\n")


if _LOG:
    with open(_LOG, "a") as log:   # proof that the hook runs in this process
        log.write(f"{os.getpid()} start {sys.argv[0]!r}\n")
    sys.addaudithook(_record)
