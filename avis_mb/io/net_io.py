"""The controller's side of the network protocol: a real-time target (or ``avis plant-server``) over UDP.

Lock-step: ``activate`` sends *start* and waits for the measurement of sample 0;
each ``write`` sends the command of sample k, and the next ``read`` waits for
the measurement of sample k + 1.  A measurement that does not come within
``timeout_s`` is asked for again by resending the command (the target answers
a repeated command with its last measurement, without stepping); each such
retry is a counted gap.  When no fresh measurement comes within the watchdog
deadline, the interface trips: it sends zero outputs, records the event, and
``read`` raises :class:`WatchdogTrip`; it stays in the fault state, sending
zeros, until :meth:`NetworkIO.reset`.

Every received packet is checked (:mod:`avis_mb.io.protocol`); rejected ones are
counted by reason (magic, version, length, checksum, type, source, stale
sequence).  Commands are clipped to the parameter set's voltage and current
limits and the clipped samples counted.
"""

from __future__ import annotations

import socket
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from avis_mb.io import protocol as proto
from avis_mb.io.interface import Command, Measurement, PlantIO
from avis_mb.model.parameters import nominal_fs_hz

__all__ = ["NetworkIO", "WatchdogTrip", "FaultError", "IOEvent"]

Array = NDArray[np.float64]


class WatchdogTrip(RuntimeError):
    """No fresh measurement within the watchdog deadline; the outputs went to zero."""


class FaultError(RuntimeError):
    """The interface is in its fault state; :meth:`NetworkIO.reset` clears it."""


@dataclass
class IOEvent:
    """A logged event of the interface (watchdog trip, reset).

    Attributes
    ----------
    time : float
        Wall-clock time of the event, ``time.time()`` [s since the epoch].
    sample : int
        Sample counter k when it happened.
    what : str
        Description (e.g. "watchdog: no measurement of sample 12 for 50.0 ms").
    """

    time: float
    sample: int
    what: str


@dataclass
class _Counters:
    sent: int = 0
    received: int = 0
    retries: int = 0
    late: int = 0
    clipped: int = 0
    rejected: Counter = field(default_factory=Counter)


class NetworkIO(PlantIO):
    """A target over UDP, behind the same read/write interface as the simulated plant.

    Parameters
    ----------
    host, port : str, int
        The target's address.
    fs_hz : float, optional
        Sample rate [Hz] (for the real-time factor and the sample times) (default the nominal parameter set's ``io.fs_hz``, :func:`avis_mb.model.parameters.nominal_fs_hz`).
    timeout_s : float
        Wait for one measurement before asking again [s].
    watchdog_s : float
        No fresh measurement for this long trips the watchdog [s].
    voltage_limit, current_limit : float
        Output limits [V], [A].
    seed : int
        Sent with *start* (a simulated target seeds its noise with it).
    bind : str
        Local address (default 127.0.0.1).
    start_timeout_s : float
        Wait for the measurement of sample 0 after *start* [s] (resent every second).
    spin : bool
        Busy-poll the socket while waiting (lower latency on a dedicated core).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 7300, fs_hz: float | None = None, timeout_s: float = 0.002,
                 watchdog_s: float = 0.05, voltage_limit: float = 10.0, current_limit: float = 2.0, seed: int = 0,
                 bind: str = "127.0.0.1", start_timeout_s: float = 30.0, spin: bool = False) -> None:
        self.address = (host, int(port))
        fs_hz = nominal_fs_hz() if fs_hz is None else fs_hz
        self.fs_hz, self.timeout_s, self.watchdog_s = fs_hz, timeout_s, watchdog_s
        self.voltage_limit, self.current_limit = voltage_limit, current_limit
        self.seed, self.bind, self.start_timeout_s, self.spin = seed, bind, start_timeout_s, spin
        self.counters = _Counters()
        self.events: list[IOEvent] = []
        self.fault = ""
        self.k = 0
        self._sock: socket.socket | None = None
        self._meas = Measurement()
        self._fresh = False
        self._last_cmd = np.zeros(7)
        self._zero = np.zeros(7)
        self._sent_at = 0.0
        self.rtt_s = np.zeros(1 << 20)
        """Time from sending a packet to receiving the measurement it asked for [s], per sample (first 2^20)."""
        self._n_rtt = 0

    # -- lifecycle -------------------------------------------------------------------
    def configure(self) -> None:
        """Open the UDP socket on ``bind`` (an OS-chosen port), with a 4 MiB receive buffer; once."""
        if self._sock is None:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.bind((self.bind, 0))
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)

    def activate(self) -> None:
        """Send *start* (with ``seed``) and wait for the measurement of sample 0; outputs start at zero.

        The sample counter k restarts at 0; *start* is resent every second for up to ``start_timeout_s``.

        Raises
        ------
        WatchdogTrip
            If no measurement of sample 0 comes within ``start_timeout_s``.
        """
        self.configure()
        self.k = 0
        self._last_cmd[:] = 0.0
        start = np.array([float(self.seed)])
        self._send(proto.START, 0, start)  # the target (re)starts: allowed to take long (start_timeout_s)
        self._await(resend=lambda: self._send(proto.START, 0, start), deadline_s=self.start_timeout_s, retry_s=1.0)
        super().activate()

    def deactivate(self) -> None:
        """Send zero outputs (unless faulted: the trip already did) and mark the interface inactive."""
        if self._sock is not None and not self.fault:
            self._send(proto.COMMAND, self.k, self._zero)  # outputs to zero
        super().deactivate()

    def close(self) -> None:
        """Close the socket (a later :meth:`configure` opens a new one)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def reset(self) -> None:
        """Leave the fault state (explicitly: the cause must be understood first) and start again."""
        self.events.append(IOEvent(time.time(), self.k, f"reset after: {self.fault}"))
        self.fault = ""
        self.activate()

    # -- samples ---------------------------------------------------------------------
    def read(self) -> Measurement:
        """The measurement of this sample (waits for it; see the module notes).

        Returns
        -------
        Measurement
            Floor and base accelerations [m/s^2, rad/s^2], stage encoder [m], the target's time [s]
            and the sample counter k.  The same object is refilled every sample.

        Raises
        ------
        FaultError
            If the interface is in its fault state.
        WatchdogTrip
            If no fresh measurement comes within ``watchdog_s``.
        """
        if self.fault:
            raise FaultError(f"interface to {self.address[0]}:{self.address[1]} is in its fault state "
                             f"({self.fault}); call reset()")
        if not self._fresh:
            self._await(resend=lambda: self._send(proto.COMMAND, self.k - 1, self._last_cmd))
        self._fresh = False
        return self._meas

    def write(self, command: Command) -> None:
        """Send the command of this sample, clipped to the limits (zeros while faulted or inactive).

        Advances the sample counter k; a clipped sample is counted in :meth:`stats`.

        Parameters
        ----------
        command : Command
            Base VCM voltages [V], clipped to +-``voltage_limit``, and stage current [A],
            clipped to +-``current_limit``.
        """
        cmd = self._last_cmd
        if self.fault or not self.active:
            cmd[:] = 0.0
        else:
            v = command.base_voltage
            cmd[:6] = np.clip(v, -self.voltage_limit, self.voltage_limit)
            cmd[6] = min(max(command.stage_current, -self.current_limit), self.current_limit)
            if np.any(cmd[:6] != v) or cmd[6] != command.stage_current:
                self.counters.clipped += 1
        self._send(proto.COMMAND, self.k, cmd)
        self.k += 1

    # -- internals -------------------------------------------------------------------
    def _send(self, kind: int, seq: int, payload: Array) -> None:
        self._sent_at = time.perf_counter()
        self._sock.sendto(proto.encode(kind, seq, self._sent_at, payload), self.address)
        self.counters.sent += 1

    def _await(self, resend, deadline_s: float | None = None, retry_s: float | None = None) -> None:
        """Receive the measurement of sample ``self.k``; resend on timeouts; trip the watchdog."""
        start = time.perf_counter()
        deadline = start + (self.watchdog_s if deadline_s is None else deadline_s)
        retry = self.timeout_s if retry_s is None else retry_s
        sock, c = self._sock, self.counters
        next_try = start + retry
        while True:
            now = time.perf_counter()
            if now >= deadline:
                self._trip(now - start)
            # spin: a non-blocking socket polled in a loop (no scheduler wake-up latency, one busy core)
            sock.settimeout(0.0 if self.spin else max(min(next_try, deadline) - now, 1e-5))
            try:
                data, src = sock.recvfrom(4096)
            except (socket.timeout, BlockingIOError):
                if time.perf_counter() >= next_try and time.perf_counter() < deadline:
                    c.retries += 1
                    resend()
                    next_try = time.perf_counter() + retry
                continue
            except ConnectionRefusedError:  # the target's port is closed (ICMP): keep waiting for the deadline
                continue
            if self._accept(data, src):
                if self._n_rtt < self.rtt_s.size:
                    self.rtt_s[self._n_rtt] = time.perf_counter() - self._sent_at
                    self._n_rtt += 1
                return

    def _accept(self, data: bytes, src: tuple) -> bool:
        """Check one datagram; True if it is the awaited measurement (then it is stored), else counted as rejected."""
        c = self.counters
        if src[0] != self.address[0] or src[1] != self.address[1]:
            c.rejected["source"] += 1
            return False
        try:
            pkt = proto.decode(data)
        except proto.PacketError as exc:
            c.rejected[exc.reason] += 1
            return False
        if pkt.type != proto.MEASUREMENT:
            c.rejected["type"] += 1
            return False
        if pkt.sequence != (self.k & 0xFFFFFFFF):
            if pkt.sequence < self.k:  # an answer to a retry that came after all, or a replayed packet
                c.late += 1
            c.rejected["sequence"] += 1
            return False
        c.received += 1
        p, m = pkt.payload, self._meas
        m.floor_acc[:], m.base_acc[:] = p[0:6], p[6:12]
        m.stage_position, m.time, m.sample = float(p[12]), float(p[13]), self.k
        self._fresh = True
        return True

    def poll(self, timeout_s: float = 0.0) -> int:
        """Process the datagrams that arrive within ``timeout_s`` (checking and counting each); returns how many.

        Parameters
        ----------
        timeout_s : float, optional
            How long to keep receiving [s]; 0 takes only what is already queued (10 us wait).

        Returns
        -------
        int
            Number of datagrams received, accepted or rejected.
        """
        sock, n = self._sock, 0
        end = time.perf_counter() + timeout_s
        while True:
            sock.settimeout(max(end - time.perf_counter(), 1e-5))
            try:
                data, src = sock.recvfrom(4096)
            except (socket.timeout, ConnectionRefusedError):
                return n
            n += 1
            self._accept(data, src)

    def _trip(self, waited: float) -> None:
        self.fault = f"watchdog: no measurement of sample {self.k} for {1e3 * waited:.1f} ms"
        self.events.append(IOEvent(time.time(), self.k, self.fault))
        try:
            self._send(proto.COMMAND, self.k, self._zero)  # outputs to zero
        except OSError:
            pass
        self._last_cmd[:] = 0.0
        raise WatchdogTrip(self.fault)

    def round_trips(self) -> Array:
        """The measured round-trip times [s].

        Returns
        -------
        ndarray, shape (n,)
            Time from sending a packet to receiving the measurement it asked for [s], one per
            accepted measurement (at most the first 2^20); a view of ``rtt_s``.
        """
        return self.rtt_s[:self._n_rtt]

    def stats(self) -> dict:
        """Counters: packets sent and received, retries (gaps), late, clipped, rejected by reason.

        Returns
        -------
        dict
            ``sent``, ``received``, ``retries``, ``late``, ``clipped`` (int), ``rejected`` (dict of
            reason to int), ``fault`` (str, empty if none) and ``events`` (list of str).
        """
        c = self.counters
        return {"sent": c.sent, "received": c.received, "retries": c.retries, "late": c.late, "clipped": c.clipped,
                "rejected": dict(c.rejected), "fault": self.fault, "events": [e.what for e in self.events]}
