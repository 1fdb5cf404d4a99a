"""Channel Access on the loopback interface only: what the tests and the demo set before any client or server
starts, so that no search, beacon or repeater packet leaves this machine.

Channel Access searches by UDP broadcast unless told otherwise (``EPICS_CA_AUTO_ADDR_LIST``), and a server
sends beacons to every interface's broadcast address (``EPICS_CAS_AUTO_BEACON_ADDR_LIST``): both are switched off
and the lists set to 127.0.0.1; the server listens on 127.0.0.1 only (``EPICS_CAS_INTF_ADDR_LIST``). The ports
are the caller's (a test picks free ones, so that it meets no other IOC).
"""

import os
import socket

#: the variables that keep Channel Access on the loopback interface, and their values
LOOPBACK = {"EPICS_CA_AUTO_ADDR_LIST": "NO", "EPICS_CA_ADDR_LIST": "127.0.0.1",
            "EPICS_CAS_INTF_ADDR_LIST": "127.0.0.1", "EPICS_CAS_AUTO_BEACON_ADDR_LIST": "NO",
            "EPICS_CAS_BEACON_ADDR_LIST": "127.0.0.1"}


def free_udp_tcp_port():
    """A port free for both TCP and UDP on 127.0.0.1 (the CA server port takes both)."""
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
                u.bind(("127.0.0.1", port))
        except OSError:
            continue
        return port
    raise OSError("no free port on 127.0.0.1")


def loopback_environment(server_port=None, repeater_port=None):
    """The variables of :data:`LOOPBACK` with a server port and a repeater (beacon) port of their own."""
    server_port = server_port or free_udp_tcp_port()
    repeater_port = repeater_port or free_udp_tcp_port()
    return {**LOOPBACK, "EPICS_CA_SERVER_PORT": str(server_port), "EPICS_CA_REPEATER_PORT": str(repeater_port),
            "EPICS_CAS_BEACON_PORT": str(repeater_port)}


def is_loopback_only(environ=None):
    """Whether ``environ`` (default this process's) keeps Channel Access on the loopback interface."""
    env = os.environ if environ is None else environ
    return all(env.get(k, "").strip().upper() == v.upper() for k, v in LOOPBACK.items())
