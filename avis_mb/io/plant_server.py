"""``avis plant-server``: the simulated plant behind the UDP protocol, a stand-in for the real-time target.

Lock-step: a *start* packet (re)builds the plant at rest with the floor
motion and sensor noise of the given seed, exactly as ``avis simulate`` does,
and answers with the measurement of sample 0; a command for sample k advances
the plant one sample and answers with the measurement of sample k + 1; a
repeated command (the client did not get the answer) is answered again without
stepping.  Anything else is rejected and counted.  ``--drop P`` loses a
fraction P of the packets in each direction on purpose (counted), to test the
client.  Binds to 127.0.0.1 unless ``--host`` says otherwise; on SIGTERM or
SIGINT it prints its counters as JSON and exits.
"""

from __future__ import annotations

import gc
import json
import os
import signal
import socket
import sys
import threading
import time
from collections import Counter

import numpy as np

from avis_mb.io import protocol as proto
from avis_mb.sim.disturbances import FloorSpectrum, FloorStream
from avis_mb.io.interface import Command
from avis_mb.model.errors import ConfigError
from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import AvisParameters
from avis_mb.sim.plant import Plant
from avis_mb.io.sim_io import SimulatedIO

__all__ = ["PlantServer", "serve"]


class PlantServer:
    """The state machine of the server (sockets aside, so tests can drive it directly).

    Parameters
    ----------
    params : AvisParameters
        Plant parameters; the sample rate is ``params.io.fs_hz`` [Hz].
    floor_level : str, optional
        VC criterion of the floor motion (e.g. "VC-D", see :class:`FloorSpectrum`), or "none" for a still floor.
    drop : float, optional
        Fraction of the packets lost on purpose in each direction [-], 0 to 1.
    drop_seed : int, optional
        Seed of the random number generator that picks the dropped packets.
    plant : str, optional
        "ideal" (default: :class:`avis_mb.sim.plant.Plant`, the controller's own model) or "experiment"
        (:class:`avis_mb.sim.experiment.ExperimentPlant`: six legs with local sensors, sensor dynamics
        and mounting errors; ``params`` then holds its values, e.g. ``experiment.toml``).

    Raises
    ------
    ConfigError
        An unknown ``plant``.
    """

    PLANTS = ("ideal", "experiment")
    """The plants the server can simulate."""

    def __init__(self, params: AvisParameters, floor_level: str = "VC-D",
                 drop: float = 0.0, drop_seed: int = 12345, plant: str = "ideal") -> None:
        if plant not in self.PLANTS:
            raise ConfigError(f"plant server: unknown plant '{plant}'; choose one of {', '.join(self.PLANTS)}")
        self.params = params
        self.plant = plant
        self.floor_level = floor_level
        self.drop = drop
        self._rng = np.random.default_rng(drop_seed)
        self.io: SimulatedIO | None = None
        self.expected = -1
        self.last_reply = b""
        self.counters = Counter()
        self._cmd = Command()
        self._seed = None

    def _start(self, seed: int) -> bytes:
        p = self.params
        fs = p.io.fs_hz
        plant = self.build_plant()
        plant.static_equilibrium()
        floor = None
        if self.floor_level != "none":
            floor = FloorStream(FloorSpectrum(level=self.floor_level), fs, seed)
        self.io = SimulatedIO(plant, floor, seed=seed + 1)
        self.io.activate()
        self.expected = 0
        return self._measurement(0)

    def warm_up(self) -> None:
        """Build and step a plant once, so that its compiled kernels are loaded (or compiled) before serving.

        A cold kernel cache compiles on the first sample, which takes longer than a client's watchdog
        waits; after this the first *start* and command answer at the usual latency.  The counters and
        the served state are left as they were.
        """
        self._start(0)
        self.io.write(self._cmd)
        self.io.read()
        self.io, self.expected, self.last_reply, self._seed = None, -1, b"", None

    def prefetch(self) -> None:
        """The served plant's next noise block and floor segment, computed ahead (:meth:`SimulatedIO.prefetch`).

        :func:`serve` (not spinning) calls it from a second thread every 50 ms, so that no answer waits for
        them; the served values are the same.
        """
        io = self.io
        if io is not None:
            io.prefetch()

    def build_plant(self):
        """A new plant at the parameters' sample rate, one integration step per sample.

        Returns
        -------
        Plant or ExperimentPlant
            :class:`avis_mb.sim.plant.Plant` for "ideal", :class:`avis_mb.sim.experiment.ExperimentPlant`
            for "experiment".
        """
        fs = self.params.io.fs_hz
        if self.plant == "experiment":
            from avis_mb.sim.experiment import ExperimentPlant

            return ExperimentPlant(self.params, fs)
        return Plant(AvisModel(self.params), fs)

    def _measurement(self, seq: int) -> bytes:
        m = self.io.read()
        payload = np.concatenate([m.floor_acc, m.base_acc, [m.stage_position, m.time]])
        self.last_reply = proto.encode(proto.MEASUREMENT, seq, time.perf_counter(), payload)
        return self.last_reply

    def handle(self, data: bytes) -> bytes | None:
        """One received datagram -> the reply to send (or None).

        *start* (re)builds the plant at rest and answers with the measurement of sample 0
        (a repeated *start* with the same seed before any command gets the same answer again);
        the command of the expected sample steps the plant and answers with the next measurement;
        a repeat of the previous command gets the last answer again; *stats* gets the counters.
        Anything else is rejected and counted.

        Parameters
        ----------
        data : bytes
            The datagram as received.

        Returns
        -------
        bytes or None
            The encoded reply packet, or None if nothing is to be sent (dropped on purpose or rejected).
        """
        c = self.counters
        if self.drop and self._rng.random() < self.drop:
            c["dropped_in"] += 1
            return None
        try:
            pkt = proto.decode(data)
        except proto.PacketError as exc:
            c[f"rejected_{exc.reason}"] += 1
            return None
        if pkt.type == proto.START:
            seed = int(pkt.payload[0])
            if self.io is not None and self.expected == 0 and seed == self._seed:
                c["repeats"] += 1  # the client did not get the first measurement yet: the same again
                reply = self.last_reply
            else:
                c["starts"] += 1
                self._seed = seed
                reply = self._start(seed)
        elif pkt.type == proto.STATS:
            return proto.encode(proto.STATS, 0, time.perf_counter(), np.array([float(v) for v in self._stat_values()]))
        elif pkt.type != proto.COMMAND or self.io is None:
            c["rejected_type"] += 1
            return None
        elif pkt.sequence == self.expected:
            cmd = self._cmd
            cmd.base_voltage[:] = pkt.payload[:6]
            cmd.stage_current = float(pkt.payload[6])
            self.io.write(cmd)
            self.expected += 1
            c["steps"] += 1
            reply = self._measurement(self.expected)
        elif pkt.sequence == self.expected - 1:
            c["repeats"] += 1
            reply = self.last_reply
        else:
            c["rejected_sequence"] += 1
            return None
        if self.drop and self._rng.random() < self.drop:
            c["dropped_out"] += 1
            return None
        return reply

    STAT_KEYS = ("steps", "repeats", "starts", "dropped_in", "dropped_out", "rejected_magic", "rejected_version",
                 "rejected_length", "rejected_checksum", "rejected_type", "rejected_sequence")

    def _stat_values(self) -> list[int]:
        return [self.counters[k] for k in self.STAT_KEYS]


def _prefetch_loop(server: PlantServer, halt: threading.Event) -> None:
    """Every 50 ms until ``halt``: :meth:`PlantServer.prefetch`, as an ordinary thread at nice 19, so that it
    takes the cores' idle time and preempts neither the server nor its client.

    A thread inherits its process's policy: under ``SCHED_FIFO`` (``bench_rt.py --server-fifo``) its FFTs
    would run at real-time priority and hold up the server's answers, so it goes back to ``SCHED_OTHER``.
    Not ``SCHED_IDLE``: starved while it holds the GIL, it would stall the server's thread waiting for it.
    """
    tid = threading.get_native_id()
    for lower in (lambda: os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0)),
                  lambda: os.setpriority(os.PRIO_PROCESS, tid, 19)):
        try:
            lower()
        except (OSError, AttributeError):
            pass
    while not halt.wait(0.05):
        server.prefetch()


def serve(params: AvisParameters, host: str = "127.0.0.1", port: int = 7300, floor_level: str = "VC-D",
          drop: float = 0.0, ready=None, spin: bool = False,
          plant: str = "ideal") -> dict:
    """Run the server until SIGTERM/SIGINT; returns (and the CLI prints) its counters.

    Parameters
    ----------
    params : AvisParameters
        Plant parameters, see :class:`PlantServer`.
    host : str, optional
        Address to bind the UDP port to.
    port : int, optional
        UDP port.
    floor_level : str, optional
        VC criterion of the floor motion, or "none".
    drop : float, optional
        Fraction of the packets lost on purpose in each direction [-].
    ready : callable, optional
        Called with the bound (address, port) once the socket is ready.
    spin : bool, optional
        Poll a non-blocking socket in a loop (lower latency, one busy core) instead of 0.2 s timeouts.
    plant : str, optional
        "ideal" (default) or "experiment", see :class:`PlantServer`.

    Returns
    -------
    dict of str to int
        Counters (steps, repeats, starts, dropped and rejected packets by reason) and ``signal``, the
        number of the signal that stopped it.

    Raises
    ------
    ConfigError
        If the address cannot be bound.
    """
    server = PlantServer(params, floor_level, drop, plant=plant)
    server.warm_up()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as exc:
        raise ConfigError(f"plant server: cannot bind {host}:{port} ({exc.strerror})") from None
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.settimeout(0.0 if spin else 0.2)  # spin: non-blocking, polled in a loop
    stop = []
    signal.signal(signal.SIGTERM, lambda signum, _: stop.append(signum))
    signal.signal(signal.SIGINT, lambda signum, _: stop.append(signum))
    if ready is not None:
        ready(sock.getsockname())
    # the noise and the floor computed ahead in a second thread, with a short GIL switch interval so that it
    # never holds up an answer for long (numpy's generator and scipy.fft release the GIL while they work);
    # not when spinning: a third busy thread on two cores then stalls a spinner for a time slice (4 ms)
    # more often than the draws it saves (14-17 answers over 1 ms in 45000 without it, 24-28 with it)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(5e-5)
    gc.freeze()  # what warm-up built is never collected: shorter collections while serving
    halt = threading.Event()
    ahead = threading.Thread(target=_prefetch_loop, args=(server, halt), name="plant-server prefetch", daemon=True)
    try:
        if not spin:
            ahead.start()
        while not stop:
            try:
                data, src = sock.recvfrom(4096)
            except (socket.timeout, BlockingIOError):
                continue
            except OSError:
                continue
            reply = server.handle(data)
            if reply is not None:
                sock.sendto(reply, src)
    finally:
        halt.set()
        if ahead.is_alive():
            ahead.join(timeout=1.0)
        sys.setswitchinterval(switch)
        gc.unfreeze()
        sock.close()
    return {**server.counters, "signal": stop[0]}


def main(params: AvisParameters, host: str, port: int, floor_level: str, drop: float,
         spin: bool = False, plant: str = "ideal") -> int:
    """``avis plant-server``: print the address, serve until SIGTERM/SIGINT, print the counters as JSON.

    Parameters
    ----------
    params : AvisParameters
        Plant parameters.
    host : str
        Address to bind the UDP port to.
    port : int
        UDP port.
    floor_level : str
        VC criterion of the floor motion, or "none".
    drop : float
        Fraction of the packets lost on purpose in each direction [-].
    spin : bool, optional
        Poll the socket in a loop instead of blocking.
    plant : str, optional
        "ideal" (default) or "experiment", see :class:`PlantServer`.

    Returns
    -------
    int
        Exit status: 143 when stopped by SIGTERM (128 + 15, as a batch system expects), 0 by Ctrl-C
        (its way to stop).
    """
    def ready(addr) -> None:
        print(f"plant server on udp://{addr[0]}:{addr[1]} (protocol version {proto.VERSION}, {plant} plant)",
              flush=True)

    counters = serve(params, host, port, floor_level, drop, ready, spin, plant)
    print(json.dumps({k: counters.get(k, 0) for k in PlantServer.STAT_KEYS}), flush=True)
    return 128 + signal.SIGTERM if counters["signal"] == signal.SIGTERM else 0


if __name__ == "__main__":  # pragma: no cover
    from avis_mb.model.parameters import nominal_parameters

    sys.exit(main(nominal_parameters(), "127.0.0.1", 7300, "VC-D", 0.0))
