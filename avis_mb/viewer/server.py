"""meshcat's web and websocket server, bound to one address (127.0.0.1 unless asked otherwise).

meshcat 0.3.2's own server calls tornado's ``listen`` without an address, so it
serves on every interface (0.0.0.0 and ::) although it prints 127.0.0.1.  This
one binds the HTTP/websocket port to ``--host`` only and the ZeroMQ command
socket to 127.0.0.1, refuses a port in use instead of moving to the next one,
prints ``zmq_url=...`` and ``web_url=...`` and stops cleanly on SIGTERM or SIGINT.

    python -m avis_mb.viewer.server --host 127.0.0.1 --port 7000 --zmq-port 6000
"""

from __future__ import annotations

import argparse
import signal
import socket
import sys

from meshcat.servers.zmqserver import ZMQWebSocketBridge


class LoopbackBridge(ZMQWebSocketBridge):
    """The meshcat bridge with its HTTP/websocket server bound to ``host``.

    Parameters
    ----------
    host : str
        Address the HTTP/websocket port is bound to (e.g. "127.0.0.1").
    port : int
        HTTP/websocket port.
    zmq_port : int
        ZeroMQ command port, bound to 127.0.0.1.
    """

    def __init__(self, host: str, port: int, zmq_port: int) -> None:
        self._bind = host
        super().__init__(zmq_url=f"tcp://127.0.0.1:{zmq_port}", host=host, port=port)

    def make_app(self):
        """meshcat's tornado application, its ``listen`` bound to ``host``.

        Returns
        -------
        tornado.web.Application
            The application of :class:`ZMQWebSocketBridge` whose ``listen(port, ...)`` passes ``address=host``.
        """
        app = super().make_app()
        listen, bind = app.listen, self._bind
        app.listen = lambda port, **kw: listen(port, address=bind, **kw)
        return app


def port_free(host: str, port: int) -> bool:
    """True if ``port`` can be bound on ``host``.

    Parameters
    ----------
    host : str
        IPv4 or IPv6 address (IPv6 if it contains ":").
    port : int
        TCP port.

    Returns
    -------
    bool
        Whether a TCP socket could be bound to (host, port) just now.
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_port(host: str = "127.0.0.1") -> int:
    """A port the OS reports free on ``host`` now.

    Parameters
    ----------
    host : str, optional
        IPv4 or IPv6 address (IPv6 if it contains ":").

    Returns
    -------
    int
        TCP port the OS assigned to a socket bound to port 0 (free now, not reserved).
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def main(argv: list[str] | None = None) -> int:
    """Command line: start the bound meshcat server and run it until SIGTERM or SIGINT.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (``--host``, ``--port``, ``--zmq-port``); ``sys.argv[1:]`` if omitted.

    Returns
    -------
    int
        Exit status: 0 after a clean stop, 2 if a port is in use.
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--host", default="127.0.0.1", help="address of the HTTP/websocket port (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=7000)
    parser.add_argument("--zmq-port", type=int, default=None, help="ZeroMQ command port on 127.0.0.1 (default: free)")
    args = parser.parse_args(argv)
    if not port_free(args.host, args.port):
        print(f"error: port {args.port} on {args.host} is in use", file=sys.stderr, flush=True)
        return 2
    zmq_port = args.zmq_port if args.zmq_port is not None else free_port()
    if not port_free("127.0.0.1", zmq_port):
        print(f"error: ZeroMQ port {zmq_port} on 127.0.0.1 is in use", file=sys.stderr, flush=True)
        return 2
    import os

    if hasattr(os, "sched_setaffinity") and (os.cpu_count() or 1) > 1:
        os.sched_setaffinity(0, {os.cpu_count() - 1})  # the viewer is not real-time: leave core 0 to the loop
    bridge = LoopbackBridge(args.host, args.port, zmq_port)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)

    def stop(*_: object) -> None:
        bridge.ioloop.add_callback_from_signal(bridge.ioloop.stop)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    bridge.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
