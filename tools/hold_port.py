#!/usr/bin/env python3
"""Run a command with a TCP socket already listening on a loopback HOST:PORT, as file descriptor FD.

`make demo CONSOLE=1` uses it: the socket is bound here, in this machine's own network namespace;
the command (tools/netns_run.sh ...) then enters the private one, where dptracker-console serves on
the inherited socket (--listen-fd FD). A browser on this machine reaches the page; DDS stays inside.

usage: tools/hold_port.py HOST:PORT FD -- CMD [ARGS...]
"""
import ipaddress
import os
import socket
import sys


def main(argv: list[str]) -> int:
    if len(argv) < 4 or argv[2] != "--":
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    address, fd, command = argv[0], int(argv[1]), argv[3:]
    host, _, port = address.rpartition(":")
    if not ipaddress.ip_address(host.strip("[]")).is_loopback:
        print(f"hold_port: error: {host} is not a loopback address", file=sys.stderr)
        return 2
    listening = socket.create_server((host.strip("[]"), int(port)))
    if listening.fileno() == fd:
        os.set_inheritable(fd, True)
        listening.detach()
    else:
        os.dup2(listening.fileno(), fd)    # the copy is inheritable
        listening.close()
    os.execvp(command[0], command)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
