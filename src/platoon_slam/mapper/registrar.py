"""The 6-DoF graph's registrations: each sweep prepared (normals, k-d tree) and registered in 3D
to the previous one, seeded with the platoon estimate, in the background or at once."""

from __future__ import annotations

import logging
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Optional

import numpy as np

from ..config import Registration3DConfig
from ..geometry import se3
from ..registration.icp3d import Cloud3D, register3d
from ..registration.neighbourhood import compact
from .estimate import CycleEstimate
from .state import MapperState

log = logging.getLogger(__name__)


def register_sweep(
    registrar: "Registrar", estimate: CycleEstimate, points_base: np.ndarray, state: MapperState
) -> None:
    """3D registration of this sweep to the previous one, seeded with the platoon estimate. A
    dead-reckoned estimate (no panel) may be metres off where the tracks slipped, so the last
    step the panels measured is tried as a second seed."""
    T3 = estimate.lifted()[0]
    seeds, skip = [], None
    # The previous cycle had no sweep (its servo stuck): this one registers past it too.
    previous_missing = bool(registrar.last_sweeps) and not len(registrar.last_sweeps[-1])
    wanted = registrar.cfg.two_back or estimate.faults.seed_dead_reckoned or previous_missing
    if wanted and state.prev2_T3 is not None:
        skip = se3.inverse(state.prev2_T3) @ state.prev_T3
    if state.prev_T3 is not None:
        seeds.append(se3.inverse(state.prev_T3) @ T3)
        if estimate.faults.seed_dead_reckoned and state.last_measured_step is not None:
            seeds.append(state.last_measured_step)
        elif not estimate.faults.seed_dead_reckoned:
            state.last_measured_step = seeds[0]
    registrar.add(estimate, points_base, seeds, skip, alone=previous_missing)
    state.prev2_T3, state.prev_T3 = state.prev_T3, T3


class Registrar:
    """Each sweep prepared (normals, k-d tree) and registered to the previous one, in order.
    In the background two worker threads do it (NumPy and SciPy release the interpreter lock)
    while the mapper goes on, at most ``AHEAD`` cycles behind it; otherwise at once."""

    AHEAD = 4

    def __init__(self, cfg: Registration3DConfig, background: bool, keep: bool = False):
        """``keep``: every sweep's prepared cloud is kept (``kept``) for the neighbourhood
        registrations after the batch solve (``cfg.neighbours``)."""
        self.cfg = cfg
        self.pool = ThreadPoolExecutor(2, thread_name_prefix="register3d") if background else None
        self._prev: Optional[Future] = None  # the previous sweep, prepared
        self._earlier: Optional[Future] = None  # the one before it
        self._pending: deque[Future] = deque()
        self.last_sweeps: list[np.ndarray] = []  # the last two sweeps' points (checkpoints)
        # every sweep prepared, by cycle index, for the neighbourhood registrations after the solve
        self.kept: Optional[dict[int, Cloud3D]] = {} if keep and cfg.neighbours else None

    def add(
        self,
        estimate: CycleEstimate,
        points_base: np.ndarray,
        seeds: list[np.ndarray],
        skip: Optional[np.ndarray] = None,
        alone: bool = False,
    ) -> None:
        """Register the sweep to the previous one from ``seeds``; with ``skip`` (the previous
        lead pose seen from the one before it) also to the sweep before, past the previous:
        ``alone`` where the previous sweep is missing, so that is the step's only registration
        (held to ``skip_min_fitness``: two sweeps apart overlap less)."""
        self.last_sweeps = (self.last_sweeps + [points_base])[-2:]
        # One task per cycle, preparing its sweep and then registering it to the previous one,
        # which the other worker began a cycle earlier. (Preparing and registering as separate
        # tasks kept one worker waiting on the other's preparation: benchmarks/bench_speed.py.)
        # In the background the two workers are the parallelism: their k-NN is single-threaded.
        cloud: Future = Future()
        earlier = self._earlier if skip is not None else None
        self._pending.append(
            self._run(
                _prepare_and_register,
                estimate,
                points_base,
                cloud,
                self._prev,
                seeds,
                self.cfg,
                1 if self.pool else -1,
                earlier,
                skip,
                self.cfg.skip_min_fitness if alone or self.cfg.two_back else self.cfg.min_fitness,
                self.kept,
            )
        )
        self._earlier, self._prev = self._prev, cloud
        while len(self._pending) > (self.AHEAD if self.pool else 0):
            self._pending.popleft().result()

    @property
    def latest(self) -> Optional[Future]:
        """The last sweep added, prepared (or being prepared)."""
        return self._prev

    def submit(self, fn, *args) -> None:
        """Another registration, in the background like the sweeps' (settled with them)."""
        self._pending.append(self._run(fn, *args))

    def keep(self, index: int, points_base: np.ndarray) -> None:
        """Keep cycle ``index``'s sweep, prepared, without registering it."""
        if self.kept is not None and (small := compact(Cloud3D.prepare(points_base, self.cfg))) is not None:
            self.kept[index] = small

    def settle(self) -> None:
        while self._pending:
            self._pending.popleft().result()

    def restore(self, last_sweeps: list[np.ndarray]) -> None:
        """The last two sweeps as a checkpoint kept them, prepared again (deterministic)."""
        self.last_sweeps = list(last_sweeps)
        prepared: list[Optional[Future]] = []
        for points in self.last_sweeps:
            done: Future = Future()
            prepared.append(done)
            done.set_result(Cloud3D.prepare(points, self.cfg, 1 if self.pool else -1))
        self._earlier, self._prev = ([None, None] + prepared)[-2:]

    def finish(self) -> None:
        self.settle()
        if self.pool is not None:
            self.pool.shutdown()
            self.pool = None

    def _run(self, fn, *args) -> Future:
        if self.pool is not None:
            return self.pool.submit(fn, *args)
        done: Future = Future()
        done.set_result(fn(*args))
        return done


def _prepare_and_register(
    estimate: CycleEstimate,
    points_base: np.ndarray,
    cloud: Future,
    previous: Optional[Future],
    seeds: list[np.ndarray],
    cfg: Registration3DConfig,
    workers: int,
    earlier: Optional[Future],
    skip: Optional[np.ndarray],
    skip_min_fitness: float,
    kept: Optional[dict[int, Cloud3D]],
) -> None:
    try:
        cloud.set_result(Cloud3D.prepare(points_base, cfg, workers))
    except BaseException as err:  # the next cycle's task waits on this cloud: it must not wait forever
        cloud.set_exception(err)
        raise
    if kept is not None and (small := compact(cloud.result())) is not None:
        kept[estimate.index] = small
    if previous is not None:
        _register_pair(estimate, cloud.result(), previous.result(), seeds, cfg)
    if earlier is not None and skip is not None:
        _register_skip(estimate, cloud.result(), earlier.result(), skip, seeds[0], cfg, skip_min_fitness)


def _register_skip(
    estimate: CycleEstimate,
    cloud: Cloud3D,
    earlier: Cloud3D,
    skip: np.ndarray,
    seed: np.ndarray,
    cfg: Registration3DConfig,
    min_fitness: float,
) -> None:
    """Where the panels missed, one registration is all that ties the lead's step: a second,
    to the sweep two back, is an independent measurement of it (their errors average in the
    graph); where the previous sweep is missing (its servo stuck), it is the only one; with
    ``two_back``, every sweep has it. Seeded through the previous pose and the first
    registration (or the platoon seed)."""
    measured = estimate.measured
    step = measured.reg3d.T if measured.reg3d_used and measured.reg3d is not None else seed
    start = skip @ step
    reg = register3d(cloud, earlier, start, cfg)
    # ``skip`` is the platoon's estimate, dead-reckoned itself after a missed panel.
    if reg.usable(start, cfg, cfg.dead_reckoning_factor, min_fitness):
        estimate.measured.reg3d_skip = reg


def _register_pair(
    estimate: CycleEstimate, cloud: Cloud3D, previous: Cloud3D, seeds: list[np.ndarray], cfg: Registration3DConfig
) -> None:
    """Register from each seed; the best usable result (settled, fit, and near its own seed)
    is used, else the first seed's is kept, unused, for the record."""
    # A seed from dead reckoning (a panel missed this cycle or the last) may be far off: allow
    # a larger correction.
    allow = cfg.dead_reckoning_factor if estimate.faults.seed_dead_reckoned else 1.0
    results = []
    for k, seed in enumerate(seeds):
        reg = register3d(cloud, previous, seed, cfg)
        moved_m, moved_deg = reg.correction(seed)
        usable = reg.usable(seed, cfg, allow)
        results.append((usable, reg.fitness, -k, reg, moved_m, moved_deg))
        if usable and k == 0:  # the platoon's seed worked: no need for another
            break
    best = max(results, key=lambda r: r[:3]) if any(r[0] for r in results) else results[0]
    usable, _, k, reg, moved_m, moved_deg = best
    estimate.measured.reg3d, estimate.measured.reg3d_used = reg, usable
    estimate.faults.reg3d_reseeded = usable and k != 0
    if not usable:
        log.info(
            "cycle %d: 3D registration not used (converged=%s, fitness=%.2f, correction %.2f m %.1f deg)",
            estimate.index,
            reg.converged,
            reg.fitness,
            moved_m,
            moved_deg,
        )
    elif k != 0:
        log.warning(
            "cycle %d: registered from the last step the panels measured, %.2f m from the dead-reckoned "
            "step (wheel slip?)",
            estimate.index,
            float(np.linalg.norm((se3.inverse(seeds[0]) @ reg.T)[:3, 3])),
        )
