"""The online estimator in its own process, so that a control loop never waits for it.

Usage:
    with BackgroundEstimator(OnlineConfig(), prior=guess) as est:
        for T_world_ee in control_loop():     # 1 kHz: FK, then
            est.add_pose(T_world_ee)          # a few microseconds: selection here, the update over there
            xi = est.twist_world()            # the latest published twist (or None), never blocks
            ...                               # IK towards the next set point
        final = est.wait()                    # every queued measurement absorbed: the estimate

The same API as :class:`~screwgraph.estimation.online_estimator.OnlineArticulationEstimator` for a control
loop (``add_pose``, ``add_position``, ``twist_world``, ``estimate``, ``n_measurements``, ``solve_batch``).
Measurement selection (2 mm / 0.5 deg) runs in the caller's process, so ``add_pose`` still says whether a
pose was selected; a selected one goes through a queue to a worker process (``spawn``: its own interpreter,
so Python's global lock is not shared with the loop) that runs an ``OnlineArticulationEstimator``. A message
is nine float64s written straight into a pipe (no pickling, no feeder thread holding the loop's lock), so
requests stay in order with the measurements before them. After
each update the worker writes the chosen type and normalised twist into shared memory under a sequence
counter (a seqlock: the reader retries while a write is under way), and whenever its queue is empty it also
sends the whole estimate (without covariance). ``estimate()`` returns the latest of those;
``wait()`` and ``solve_batch()`` block until the worker has caught up and answered.

A real arm's loop would use this; the simulated trials keep the estimator in the loop, where the result of
a trial must not depend on how fast the machine is.
"""

from __future__ import annotations

import multiprocessing
import queue
import time

import numpy as np

from screwgraph.errors import EstimationError
from screwgraph.estimation.articulation_estimate import ArticulationEstimate
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.estimation.measurement_selection import MeasurementIntake, MeasurementSelector
from screwgraph.screw import JointType

#: The shared record: sequence, measurements absorbed, type code (-1: no estimate yet), twist (6).
_SEQ, _N, _TYPE, _XI = 0, 1, 2, slice(3, 9)
_TYPES = (JointType.RIGID, JointType.REVOLUTE, JointType.PRISMATIC)
#: The first float of a message to the worker.
_MEASUREMENT, _ESTIMATE, _ESTIMATE_WITH_COVARIANCE, _SOLVE, _STOP = 0.0, 1.0, 2.0, 3.0, 4.0
#: How long ``wait`` and ``solve_batch`` wait for the worker by default (s).
DEFAULT_TIMEOUT_S = 120.0


class BackgroundEstimator(MeasurementIntake):
    """An ``OnlineArticulationEstimator`` in a worker process; see the module."""

    def __init__(self, config=None, prior: TwistPrior | None = None, position_only: bool = False,
                 type_prior: dict[JointType, float] | None = None):
        from screwgraph.estimation.online_estimator import OnlineConfig

        config = OnlineConfig() if config is None else config
        context = multiprocessing.get_context("spawn")
        self.position_only = position_only
        self.selector = MeasurementSelector(config.min_distance_m, np.deg2rad(config.min_angle_deg))
        self._shared = context.RawArray("d", 9)
        self._shared[_TYPE] = -1.0
        worker_end, self._inbox = context.Pipe(duplex=False)
        self._outbox = context.Queue()
        self._process = context.Process(target=_serve, args=(config, prior, position_only, type_prior,
                                                             worker_end, self._outbox, self._shared), daemon=True)
        self._process.start()
        self._n = 0
        self._estimate: ArticulationEstimate | None = None
        self._requests = 0

    # -- the control loop's side ---------------------------------------------------------------------
    @property
    def n_measurements(self) -> int:
        """Selected measurements so far (some may still be in the worker's queue: see :attr:`lag`)."""
        return self._n

    @property
    def lag(self) -> int:
        """Selected measurements the worker has not absorbed yet."""
        return self._n - int(self._read()[1])

    def _take(self, p, t, q) -> bool:
        """Send one selected measurement to the worker."""
        self._check_alive()
        message = np.full(9, np.nan)
        message[0], message[1:4] = _MEASUREMENT, p
        if t is not None:
            message[4] = t
        if q is not None:
            message[5:] = q
        self._inbox.send_bytes(message.tobytes())
        self._n += 1
        return True

    def twist_world(self) -> np.ndarray | None:
        """The latest normalised twist the worker published (zeros when rigid, None before any estimate)."""
        _, _, code, xi = self._read()
        return None if code < 0 else xi

    def joint_type(self) -> JointType | None:
        _, _, code, _ = self._read()
        return None if code < 0 else _TYPES[int(code)]

    def estimate(self, covariance: bool = False) -> ArticulationEstimate | None:
        """The latest whole estimate the worker sent (it sends one whenever it has caught up); no covariance
        (``covariance=True`` asks the worker and waits, as :meth:`wait` does)."""
        if covariance:
            return self._ask(_ESTIMATE_WITH_COVARIANCE)
        self._drain()
        return self._estimate

    # -- blocking requests ----------------------------------------------------------------------------
    def wait(self, timeout_s: float = DEFAULT_TIMEOUT_S) -> ArticulationEstimate | None:
        """Block until every queued measurement is absorbed; the estimate then (None before 3 measurements)."""
        return self._ask(_ESTIMATE, timeout_s)

    def solve_batch(self, timeout_s: float = DEFAULT_TIMEOUT_S) -> ArticulationEstimate:
        """A batch re-solve in the worker, after every queued measurement; blocks until it is done."""
        return self._ask(_SOLVE, timeout_s)

    def close(self) -> None:
        """Stop the worker (queued measurements are dropped)."""
        if self._process.is_alive():
            self._inbox.send_bytes(np.r_[_STOP, np.zeros(8)].tobytes())
            self._process.join(timeout=10.0)
            if self._process.is_alive():
                self._process.terminate()

    def __enter__(self) -> "BackgroundEstimator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: the daemon worker goes with it
            pass

    # -- internals ------------------------------------------------------------------------------------
    def _read(self) -> tuple[int, int, float, np.ndarray]:
        """The shared record, read between two equal, even sequence numbers (a write takes microseconds; a
        worker that died inside one would leave the number odd, which is checked after many tries)."""
        shared = self._shared
        for tries in range(1, 1_000_001):
            before = shared[_SEQ]
            if int(before) % 2 == 0:
                record = np.frombuffer(shared, dtype=float).copy()
                if shared[_SEQ] == before:
                    return int(before), int(record[_N]), float(record[_TYPE]), record[_XI]
            if tries % 10_000 == 0:
                self._check_alive()
        raise EstimationError("the background estimator's shared record stayed mid-write")

    def _drain(self) -> None:
        while True:
            try:
                kind, payload = self._outbox.get_nowait()
            except queue.Empty:
                return
            self._receive(kind, payload)

    def _receive(self, kind, payload) -> None:
        if kind == "estimate" and payload is not None:
            self._estimate = payload
        elif kind == "error":
            raise EstimationError(f"the background estimator failed: {payload}")

    def _ask(self, what: float, timeout_s: float = DEFAULT_TIMEOUT_S):
        self._check_alive()
        self._requests += 1
        ticket = self._requests
        self._inbox.send_bytes(np.r_[what, ticket, np.zeros(7)].tobytes())
        name = {_ESTIMATE: "estimate", _ESTIMATE_WITH_COVARIANCE: "estimate", _SOLVE: "solve_batch"}[what]
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise EstimationError(f"the background estimator did not answer {name} within {timeout_s:.0f} s")
            try:
                message = self._outbox.get(timeout=min(remaining, 1.0))
            except queue.Empty:
                self._check_alive()
                continue
            if message[0] == "answer" and message[2] == ticket:
                if isinstance(message[1], Exception):
                    raise message[1]
                if message[1] is not None and what != _ESTIMATE_WITH_COVARIANCE:
                    self._estimate = message[1]
                return message[1]
            self._receive(*message[:2])

    def _check_alive(self) -> None:
        if not self._process.is_alive():
            raise EstimationError(f"the background estimator's process has stopped (exit code {self._process.exitcode})")


def _publish(shared, estimator) -> None:
    """Write the estimator's latest type and twist under the sequence counter."""
    xi = estimator.twist_world()
    code = -1.0
    if xi is not None:
        code = float(_TYPES.index(estimator._chosen))
    shared[_SEQ] += 1.0  # odd: a write is under way
    shared[_N] = estimator.n_measurements
    shared[_TYPE] = code
    if xi is not None:
        shared[_XI] = list(xi)
    shared[_SEQ] += 1.0


def _serve(config, prior, position_only, type_prior, inbox, outbox, shared) -> None:
    """The worker: absorb measurements in order, publish after each, answer requests once caught up."""
    from screwgraph.estimation.online_estimator import OnlineArticulationEstimator

    estimator = OnlineArticulationEstimator(config, prior, position_only, type_prior)
    sent = -1
    while True:
        message = np.frombuffer(inbox.recv_bytes(), dtype=float)
        code = message[0]
        if code == _STOP:
            return
        try:
            if code == _MEASUREMENT:
                t = None if np.isnan(message[4]) else float(message[4])
                q = None if np.isnan(message[5]) else message[5:]
                estimator.add_measurement(message[1:4], t, q)
                _publish(shared, estimator)
            else:
                if code == _SOLVE:
                    answer = estimator.solve_batch()
                    _publish(shared, estimator)
                else:
                    answer = estimator.estimate(covariance=code == _ESTIMATE_WITH_COVARIANCE)
                outbox.put(("answer", answer, int(message[1])))
                continue
        except Exception as error:  # noqa: BLE001 - reported to the caller, who raises it
            if code == _MEASUREMENT:
                outbox.put(("error", repr(error)))
            else:
                outbox.put(("answer", error, int(message[1])))
            continue
        if not inbox.poll() and estimator.n_measurements != sent and estimator.n_measurements >= 3:
            outbox.put(("estimate", estimator.estimate(covariance=False)))
            sent = estimator.n_measurements
