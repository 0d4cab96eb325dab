"""The links a presenter hands out: the address to put in them and the join link.

A server bound to every interface (``0.0.0.0``) is reached on this machine's LAN address,
which is found by reading the interface table (nothing is sent).
"""

from __future__ import annotations

import ipaddress
import socket
import struct

from server.access import AccessPolicy

SIOCGIFADDR = 0x8915
"""Linux ioctl: an interface's IPv4 address."""


def display_host(host: str) -> str:
    """The address to put in links: a wildcard bind becomes this machine's LAN address."""
    if host not in ("0.0.0.0", "::", ""):
        return host
    return next(iter(lan_addresses()), "127.0.0.1")


def lan_addresses() -> list[str]:
    """This machine's IPv4 addresses outside loopback (Linux interfaces; none elsewhere)."""
    try:
        import fcntl
    except ImportError:
        return []
    found = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        for _, name in socket.if_nameindex():
            request = struct.pack("256s", name[:15].encode())
            try:
                answer = fcntl.ioctl(probe.fileno(), SIOCGIFADDR, request)
            except OSError:
                continue
            address = socket.inet_ntoa(answer[20:24])
            if not ipaddress.ip_address(address).is_loopback:
                found.append(address)
    return found


def presenter_link(base: str, policy: AccessPolicy, path: str = "/") -> str:
    """``base`` (``http://host:port``) and ``path`` with the presenter's token, when one is in
    force."""
    return f"{base}{path}?token={policy.token}" if policy.token else f"{base}{path}"


def join_link(base: str, policy: AccessPolicy) -> str | None:
    """The audience's link to ``base``, or None when no audience may join."""
    if policy.open or policy.audience == "nobody":
        return None
    return f"{base}/?join={policy.join_code}" if policy.audience == "code" else f"{base}/"
