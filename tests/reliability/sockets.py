"""Which sockets a set of processes holds, from /proc (Linux): /proc/<pid>/fd links
``socket:[inode]`` matched against /proc/net/{tcp,tcp6,udp,udp6}."""
from __future__ import annotations

import os
import socket
import struct
from dataclasses import dataclass

TCP_LISTEN = "0A"


@dataclass(frozen=True)
class Sock:
    proto: str  # tcp, tcp6, udp, udp6
    address: str
    port: int
    state: str  # hex TCP state; 0A = LISTEN, 07 = UDP "closed" (bound)
    pid: int

    @property
    def listening(self) -> bool:
        return self.proto.startswith("udp") or self.state == TCP_LISTEN

    @property
    def loopback(self) -> bool:
        return self.address == "127.0.0.1" or self.address.startswith("127.") or self.address == "::1"


def _address(hex_addr: str, v6: bool) -> str:
    raw = bytes.fromhex(hex_addr)
    if not v6:
        return socket.inet_ntop(socket.AF_INET, struct.pack("<I", int(hex_addr, 16)))
    # /proc/net/tcp6 prints the address as four host-order 32-bit words
    words = struct.unpack("<4I", raw)
    return socket.inet_ntop(socket.AF_INET6, struct.pack(">4I", *words))


def _table(proto: str) -> dict[int, tuple[str, int, str]]:
    out = {}
    try:
        with open(f"/proc/net/{proto}") as table:
            next(table)
            for line in table:
                cols = line.split()
                local, state, inode = cols[1], cols[3], int(cols[9])
                addr, port = local.split(":")
                out[inode] = (_address(addr, proto.endswith("6")), int(port, 16), state)
    except FileNotFoundError:
        pass
    return out


def socket_inodes(pid: int) -> set[int]:
    inodes = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(int(target[8:-1]))
    except OSError:
        pass
    return inodes


def sockets_of(pids) -> list[Sock]:
    tables = {proto: _table(proto) for proto in ("tcp", "tcp6", "udp", "udp6")}
    out = []
    for pid in pids:
        for inode in socket_inodes(pid):
            for proto, table in tables.items():
                if inode in table:
                    addr, port, state = table[inode]
                    out.append(Sock(proto, addr, port, state, pid))
    return out


def descendants(pid: int) -> list[int]:
    """Every live descendant of ``pid`` (from /proc/<pid>/stat's ppid)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as stat:
                ppid = int(stat.read().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out
