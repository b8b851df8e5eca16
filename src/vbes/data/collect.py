"""``vbes collect``: render scenes and run behaviors from them, in parallel, resumably.

Work is cut into scenes: a worker resets the env on the scene's object, drop position and
seed, renders every rig camera at the settled state, then runs each of the scene's trials
(the env resets to the same settled state; the episode seed sets the goal), and encodes the
results into the store's chunk bytes (compression is the costly part of writing). The
driver is the only writer: it writes those bytes and commits each finished scene
(:mod:`vbes.data.store`), so a kill loses only the scenes in flight and a rerun of the same
command does only the rest.

Both backends run the same :class:`SceneWorker` through the same driver loop: ``local``
keeps one in each of N spawned processes, ``ray`` one in each of N Ray actors (a local Ray
instance with N CPUs, or an existing cluster by address, using all its CPUs). A worker lost
mid-scene (a crashed process, a dead Ray node) has its scene run again elsewhere.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import multiprocessing
import os
import signal
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from vbes.config import ConfigError, from_dict, require
from vbes.data.plan import CollectConfig, Resolved, ScenePlan, make_env, resolve
from vbes.data.store import SceneStore, host_session, make_header, other_mujoco

Backend = Literal["local", "ray"]
#: Times a scene is retried after its worker was lost, before the collection gives up.
RETRIES = 2


#: Extra result entry (not stored): the worker's CPU seconds for the scene.
CPU_SECONDS = "cpu_seconds"


class WorkerLostError(RuntimeError):
    """The process or actor running a scene died; the scene can run again elsewhere."""


@dataclass
class Job:
    """What every worker needs, as plain data (sent once to each process or actor)."""

    task: str
    catalogue: dict[str, Any]
    library: dict[str, Any]
    env: dict[str, Any]
    views: int
    image_size: tuple[int, int] = (0, 0)
    """Height and width of the rendered views (what the store's chunks hold)."""
    trials: int = 0
    """Trials per scene in the store."""

    @staticmethod
    def of(resolved: Resolved) -> Job:
        from vbes.config import to_dict

        return Job(
            resolved.config.task or resolved.library.task,
            to_dict(resolved.catalogue_config),
            dataclasses.asdict(resolved.library),
            resolved.env,
            len(resolved.cameras),
            resolved.image_size,
            resolved.trials_per_scene,
        )

    def worker_class(self) -> type:
        """What each process or actor runs (the evaluation's job runs another worker)."""
        return SceneWorker


class SceneWorker:
    """Holds a catalogue, a library and an env; turns a scene plan into its results."""

    def __init__(self, job: Job, worker_process: bool = True):
        from vbes.behaviors.base import LibrarySpec, build_library
        from vbes.behaviors.runner import one_thread
        from vbes.objects.catalogue import CatalogueConfig, build_catalogue
        from vbes.objects.transport_items import (
            TransportCatalogueConfig,
            build_transport_catalogue,
            is_transport_config,
        )
        from vbes.sim.settle import SettleCheck

        if worker_process:
            one_thread()
        self.job = job
        self.catalogue: Any
        if is_transport_config(job.catalogue):
            config = from_dict(TransportCatalogueConfig, job.catalogue, "catalogue")
            self.catalogue = build_transport_catalogue(config, SettleCheck())
        else:
            config = from_dict(CatalogueConfig, job.catalogue, "catalogue")
            self.catalogue = build_catalogue(config, validator=SettleCheck(), workers=1)
        self.behaviors = build_library(from_dict(LibrarySpec, job.library, "library"))
        self.env = make_env(job.task, job.env)
        self._encoder: Any = None

    def ready(self) -> int:
        return os.getpid()

    def run(self, scene: dict[str, Any]) -> dict[str, Any]:
        """Render the scene and run its trials; the store's chunk files of its results as
        bytes (:class:`~vbes.data.store.SceneEncoder`: encoding here keeps the one writer
        cheap) and the CPU seconds it took (``CPU_SECONDS``)."""
        from vbes.data.schema import layout
        from vbes.data.store import SceneEncoder

        cpu = time.process_time()
        if self._encoder is None:
            self._encoder = SceneEncoder(layout(self.job.views, *self.job.image_size, self.job.trials))
        out: dict[str, Any] = dict(self._encoder.encode(self.scene_arrays(scene)))
        out[CPU_SECONDS] = np.float64(time.process_time() - cpu)
        return out

    def scene_arrays(self, scene: dict[str, Any]) -> dict[str, np.ndarray]:
        """One scene's results, as arrays named as in the store layout."""
        options = self.reset(scene)
        views = self.env.unwrapped.render_views(camera_ids=list(range(self.job.views)), segmentation=False)
        return {
            "scenes/rgb": np.stack([v.rgb for v in views]),
            "scenes/depth": np.stack([v.depth for v in views]),
            "scenes/intrinsics": np.stack([v.K for v in views]),
            "scenes/world_T_cam": np.stack([v.world_T_cam for v in views]),
            **self.run_trials(scene, options),
        }

    def reset(self, scene: dict[str, Any]) -> dict[str, Any]:
        """Reset the env to the scene's settled state; the reset options that give it."""
        from vbes.objects.catalogue import Configuration
        from vbes.objects.transport_items import TransportCatalogue, TransportConfiguration

        options: dict[str, Any]
        if isinstance(self.catalogue, TransportCatalogue):
            transport = TransportConfiguration(scene["object"], scene["yaw"], scene["seed"])
            options = self.catalogue.reset_options(transport, np.asarray(scene["xy"]))
        else:
            conf = Configuration(scene["object"], scene["scale"], scene["yaw"], scene["pose"])
            obj, tilt = self.catalogue.instantiate(conf)
            xy = np.asarray(scene["xy"])
            options = {"object": obj, "object_tilt": tilt, "object_yaw": conf.yaw, "object_xy": xy}
        self.env.reset(seed=scene["seed"], options=options)
        return options

    def run_trials(self, scene: dict[str, Any], options: dict[str, Any]) -> dict[str, np.ndarray]:
        """The object's start box and pose (the env must be at the scene's settled state), then
        every trial of the scene, each from that state."""
        from vbes.behaviors.runner import run_episode

        raw = self.env.unwrapped
        start = raw.abstract_state()
        n = len(scene["behaviors"])
        out: dict[str, np.ndarray] = {
            "scenes/box_center": start.box_center,
            "scenes/box_half_extents": start.box_half_extents,
            "scenes/object_pose": np.concatenate([start.object_centroid, start.object_quat]),
            "trials/success": np.zeros(n, np.uint8),
            "trials/final_distance": np.zeros(n, np.float32),
            "trials/steps": np.zeros(n, np.int32),
            "trials/blowup": np.zeros(n, np.uint8),
            "trials/goal": np.zeros((n, 3), np.float32),
            "trials/final_pose": np.zeros((n, 7), np.float32),
        }
        for t, (b, seed) in enumerate(zip(scene["behaviors"], scene["trial_seeds"], strict=True)):
            result = run_episode(self.env, self.behaviors[b], seed, options)
            end = raw.abstract_state()
            out["trials/success"][t] = result.success
            out["trials/final_distance"][t] = result.final_distance
            out["trials/steps"][t] = result.steps
            out["trials/blowup"][t] = result.blowup
            out["trials/goal"][t] = end.goal
            out["trials/final_pose"][t] = np.concatenate([end.object_centroid, end.object_quat])
        return out


# ------------------------------------------------------------------ local processes
_WORKER: SceneWorker | None = None


def _die_with_parent() -> None:
    """Ask Linux to kill this process when its parent dies (a SIGKILLed driver leaves no
    orphans running scenes nobody will commit)."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _init_process(job: Job) -> None:
    global _WORKER
    _die_with_parent()
    # A worker keeps nothing: skip the interpreter's seconds-long teardown of MuJoCo, GL and
    # friends when the pool shuts it down (results are already sent; atexit runs first).
    atexit.register(os._exit, 0)
    _WORKER = job.worker_class()(job)


def _ready_process() -> int:
    assert _WORKER is not None
    time.sleep(0.05)  # so that one started process cannot answer for all the others
    return _WORKER.ready()


def _run_process(scene: dict[str, Any]) -> dict[str, Any]:
    assert _WORKER is not None
    return _WORKER.run(scene)


class LocalBackend:
    """N spawned processes, each with its own worker (spawn: no GL or lock state is
    inherited from the driver)."""

    name = "local"

    def __init__(self, job: Job, workers: int):
        self.job, self.slots = job, workers
        self._pool: ProcessPoolExecutor | None = None
        self._pending: dict[Future, dict[str, Any]] = {}

    def start(self) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(self.slots, mp_context=ctx, initializer=_init_process, initargs=(self.job,))
        pids: set[int] = set()
        while len(pids) < self.slots:  # every process has built its worker
            pids |= {f.result() for f in [self._pool.submit(_ready_process) for _ in range(self.slots)]}

    def submit(self, scene: dict[str, Any]) -> None:
        assert self._pool is not None
        self._pending[self._pool.submit(_run_process, scene)] = scene

    def wait(self) -> list[tuple[dict[str, Any], dict[str, Any] | BaseException]]:
        done, _ = wait(list(self._pending), return_when=FIRST_COMPLETED)
        out: list[tuple[dict[str, Any], dict[str, Any] | BaseException]] = []
        broken = False
        for f in done:
            scene = self._pending.pop(f)
            err = f.exception()
            if isinstance(err, BrokenProcessPool):
                broken = True
                err = WorkerLostError(f"a worker process died while running scene {scene['index']}")
            out.append((scene, err if err is not None else f.result()))
        if broken:  # every other scene in flight is lost too: restart the pool
            out += [(s, WorkerLostError("worker pool restarted")) for s in self._pending.values()]
            self._pending.clear()
            self.stop()
            self.start()
        return out

    def stop(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None


class RayBackend:
    """One worker per Ray actor (restarted by Ray if its process dies)."""

    name = "ray"

    def __init__(self, job: Job, workers: int, address: str | None):
        self.job, self.workers, self.address = job, workers, address
        self.slots = workers
        self._actors: list[Any] = []
        self._idle: list[Any] = []
        self._pending: dict[Any, tuple[Any, dict[str, Any]]] = {}
        self._started_ray = False

    def start(self) -> None:
        import logging

        try:
            import ray
        except ImportError:
            raise ConfigError("backend: 'ray' needs the ray package (pip install 'ray[default]')") from None
        env_vars = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address, runtime_env={"env_vars": env_vars}, logging_level=logging.WARNING)
            else:
                ray.init(num_cpus=self.workers, include_dashboard=False, logging_level=logging.WARNING)
            self._started_ray = True
        count = int(ray.cluster_resources().get("CPU", 1)) if self.address else self.workers
        actor = ray.remote(num_cpus=1, max_restarts=RETRIES, max_task_retries=RETRIES)(self.job.worker_class())
        self._actors = [actor.remote(self.job) for _ in range(count)]
        ray.get([a.ready.remote() for a in self._actors])
        self._idle = list(self._actors) * 2  # two scenes queued per actor
        self.slots = count

    def submit(self, scene: dict[str, Any]) -> None:
        actor = self._idle.pop()
        self._pending[actor.run.remote(scene)] = (actor, scene)

    def wait(self) -> list[tuple[dict[str, Any], dict[str, Any] | BaseException]]:
        import ray
        from ray.exceptions import RayActorError, WorkerCrashedError

        ready, _ = ray.wait(list(self._pending), num_returns=1)
        out: list[tuple[dict[str, Any], dict[str, Any] | BaseException]] = []
        for ref in ready:
            actor, scene = self._pending.pop(ref)
            self._idle.append(actor)
            try:
                out.append((scene, ray.get(ref)))
            except (RayActorError, WorkerCrashedError) as err:
                out.append((scene, WorkerLostError(f"Ray worker lost while running scene {scene['index']}: {err}")))
            except ray.exceptions.RayTaskError as err:
                out.append((scene, err.as_instanceof_cause()))
        return out

    def stop(self) -> None:
        import ray

        for a in self._actors:
            ray.kill(a)
        self._actors, self._idle, self._pending = [], [], {}
        if self._started_ray:
            ray.shutdown()
            self._started_ray = False


def make_backend(job: Job, backend: str, workers: int, ray_address: str | None = None) -> LocalBackend | RayBackend:
    require(backend in ("local", "ray"), "backend", "local or ray", backend)
    require(workers >= 1, "workers", "an integer >= 1", workers)
    if backend == "ray":
        return RayBackend(job, workers, ray_address)
    if ray_address:
        raise ConfigError("ray_address: only with backend 'ray'")
    return LocalBackend(job, workers)


def run_scenes(
    backend: LocalBackend | RayBackend, scenes: list[ScenePlan]
) -> Iterator[tuple[ScenePlan, dict[str, Any]]]:
    """Results of ``scenes`` as they finish. Two scenes per worker are in flight, and the
    queue is refilled before results are handed over, so workers never wait on the writer.
    A scene whose worker was lost runs again, up to RETRIES times. The backend must be started."""
    todo = list(reversed(scenes))
    by_index = {s.index: s for s in scenes}
    tries: dict[int, int] = {}
    in_flight = 0

    def fill() -> None:
        nonlocal in_flight
        while todo and in_flight < 2 * backend.slots:
            backend.submit(dataclasses.asdict(todo.pop()))
            in_flight += 1

    while todo or in_flight:
        fill()
        finished = backend.wait()
        in_flight -= len(finished)
        ready = []
        for scene, result in finished:
            plan = by_index[scene["index"]]
            if isinstance(result, WorkerLostError):
                tries[plan.index] = tries.get(plan.index, 0) + 1
                if tries[plan.index] > RETRIES:
                    raise RuntimeError(f"scene {plan.index}: {result} ({RETRIES} retries used)")
                todo.append(plan)
            elif isinstance(result, BaseException):
                raise result
            else:
                ready.append((plan, result))
        fill()
        yield from ready


@dataclass
class CollectReport:
    path: str
    scenes: int
    trials: int
    committed_before: int
    new_scenes: int
    new_trials: int
    seconds: float
    """Wall time of this run's collection loop (workers already started)."""
    startup_seconds: float
    backend: str
    workers: int
    worker_cpu_seconds: float = 0.0
    """CPU time the workers spent on this run's scenes (independent of other load)."""
    repaired: list[str] = dataclasses.field(default_factory=list)
    """Damage found when the store was reopened (those scenes are among the new ones)."""

    @property
    def trials_per_s(self) -> float:
        return self.new_trials / self.seconds if self.seconds > 0 else float("nan")


def check_plan(plan: list[ScenePlan], behaviors: int) -> None:
    """ConfigError unless ``plan`` is a store's plan: scenes indexed 0..N-1 in order, each with
    the same number (>= 1) of trials of behaviors of the library, one seed per trial."""
    if not plan:
        raise ConfigError("plan: expected at least one scene")
    trials = len(plan[0].behaviors)
    for i, scene in enumerate(plan):
        if scene.index != i:
            raise ConfigError(f"plan[{i}].index: expected {i} (scenes in order), got {scene.index}")
        if len(scene.behaviors) != trials or len(scene.trial_seeds) != trials or trials < 1:
            raise ConfigError(f"plan[{i}]: expected {trials} trials with one seed each, like plan[0]")
        if any(not 0 <= b < behaviors for b in scene.behaviors):
            raise ConfigError(f"plan[{i}].behaviors: expected indices 0..{behaviors - 1}, got {list(scene.behaviors)}")


def collect(
    config: CollectConfig,
    out: str | os.PathLike,
    workers: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    plan: list[ScenePlan] | None = None,
) -> CollectReport:
    """Collect (or resume collecting) ``config`` into the store at ``out``; a resumed store is
    checked first and its damaged scenes are collected again (``CollectReport.repaired``).
    ``plan``: these scenes and trials instead of ``config``'s own draw (an active collection's
    round: :func:`check_plan` rules)."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"workers: expected an integer >= 1 (leave it out for all cores), got {workers!r}")
    workers = workers or os.cpu_count() or 1
    started = time.perf_counter()
    resolved = resolve(config, workers=workers)
    if plan is not None:
        check_plan(plan, len(resolved.library.behaviors))
        resolved = dataclasses.replace(resolved, plan=list(plan))
    job = Job.of(resolved)
    runner = make_backend(job, backend, workers, ray_address)
    header = make_header(resolved)
    session = host_session(backend=backend, workers=workers, git_commit=header["git_commit"])
    with SceneStore.open_for_writing(out, header, resolved.plan, session) as store:
        others = other_mujoco(store.header)
        if others and progress:
            print(
                f"[collect] {out}: resuming scenes collected under MuJoCo {', '.join(others)} with "
                f"{session['mujoco_version']}; outcomes may differ between versions (BENCHMARKS.md)"
            )
        done = set(store.committed)
        todo = [s for s in resolved.plan if s.index not in done]
        per_scene = resolved.trials_per_scene
        report = CollectReport(
            path=str(out),
            scenes=len(resolved.plan),
            trials=len(resolved.plan) * per_scene,
            committed_before=len(done),
            new_scenes=0,
            new_trials=0,
            seconds=0.0,
            startup_seconds=0.0,
            backend=backend,
            workers=workers,
            repaired=list(store.repaired),
        )
        if not todo:
            return report
        loop_start = None
        try:
            runner.start()
            report.startup_seconds = time.perf_counter() - started
            loop_start = time.perf_counter()
            with tqdm(
                total=report.trials,
                initial=len(done) * per_scene,
                desc=f"collect {resolved.library.name}",
                unit="trial",
                disable=not progress,
                smoothing=0.1,
            ) as bar:
                for plan, result in run_scenes(runner, todo):
                    store.write_encoded(plan.index, result)
                    report.new_scenes += 1
                    report.new_trials += per_scene
                    report.worker_cpu_seconds += float(result[CPU_SECONDS])
                    bar.set_postfix_str(f"scenes {len(done) + report.new_scenes}/{report.scenes}", refresh=False)
                    bar.update(per_scene)
        finally:
            if loop_start is not None:
                report.seconds = time.perf_counter() - loop_start
            runner.stop()
            store.update_session(scenes=report.new_scenes, trials=report.new_trials, seconds=round(report.seconds, 1))
    return report
