"""The parallel, batched runner: N simulator workers, one policy in the main process.

Each worker (spawned, one environment each) runs episodes and sends an observation whenever it
needs a chunk; the main process gathers every worker that is waiting and answers them.

Batch invariance: a policy's answer for one sample inside a batch differs from its answer alone by
~1e-7 (the kernels' reduction order depends on the batch), the simulator amplifies that, and which
workers share a call depends on timing. So by default (``policy_batching="per_sample"``) the policy is
called once per waiting sample: an episode is then a pure function of its ids, whatever the number of
workers, ``batch_wait_s`` or a resume (the sim tests check it bit for bit). ``"batched"`` makes one call
for all waiting workers: faster for a large policy on a GPU, but episodes may differ between runs.
Padding every call to one fixed batch was measured too (benchmarks/bench_batch_invariance.py): it is not
invariant once workers on different tasks share a call (instructions of different lengths).

A worker that dies, hangs or raises is restarted and its episode retried once; a second failure is
recorded as a crash. A policy that raises, or answers with a bad chunk, is recorded as a crash for
the episodes it failed (retrying a deterministic policy would fail again); each answer is validated
per episode, so one bad sample does not crash the others.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any, Callable

from .cpu_share import threads_per_worker, worker_environment
from .env import EpisodeSpec, ObsRequest
from .policies import LoadedPolicy
from .policy_calls import POLICY_BATCHING, predict_chunks, share_cores_with_workers
from .protocol import GRIPPER_CONVENTIONS, NOISE_SEEDINGS, NUM_WAIT_STEPS, PROPRIO_ROTATIONS
from .run_records import RunStats, episode_record
from .suites import TaskInfo
from .worker import worker_main

log = logging.getLogger(__name__)
__all__ = ["Job", "POLICY_BATCHING", "RunStats", "RunnerOptions", "WorkerPool", "predict_chunks"]


@dataclass
class RunnerOptions:
    workers: int = 2
    resolution: int = 256
    gripper_convention: str = "libero"
    proprio_rotation: str = "robosuite"
    worker_timeout_s: float = 900.0  # no message from a busy worker for this long: it hangs
    max_retries: int = 1
    render_every_step: bool = False  # True: render at every step (slower; the policy's frames are identical)
    batch_wait_s: float = 0.0  # hold a batch up to this long for busy workers to join (slow policies)
    policy_batching: str = "per_sample"  # "per_sample": batch-invariant episodes; "batched": one call
    worker_threads: int | None = None  # threads per worker for the renderer etc. (None: cores // workers)
    noise_seeding: str = "chunk"  # recorded with every episode (identity); the specs carry it to the workers

    def __post_init__(self) -> None:
        if self.policy_batching not in POLICY_BATCHING:
            raise ValueError(f"policy_batching {self.policy_batching!r}: expected one of {POLICY_BATCHING}")
        if self.workers < 1:
            raise ValueError(f"workers: expected >= 1, got {self.workers}")
        if self.noise_seeding not in NOISE_SEEDINGS:
            raise ValueError(f"noise_seeding {self.noise_seeding!r}: expected one of {NOISE_SEEDINGS}")
        if self.worker_threads is not None and self.worker_threads < 1:
            raise ValueError(f"worker_threads: expected >= 1 or null, got {self.worker_threads}")
        if self.gripper_convention not in GRIPPER_CONVENTIONS:
            raise ValueError(f"gripper_convention {self.gripper_convention!r}: expected one of {GRIPPER_CONVENTIONS}")
        if self.proprio_rotation not in PROPRIO_ROTATIONS:
            raise ValueError(f"proprio_rotation {self.proprio_rotation!r}: expected one of {PROPRIO_ROTATIONS}")


@dataclass
class Job:
    spec: EpisodeSpec
    task: TaskInfo
    video_path: str | None = None

    @property
    def key(self) -> tuple:
        s = self.spec
        return (s.eval_seed, s.suite, s.task_id, s.trial)


class _Worker:
    def __init__(self, ctx: Any, index: int, resolution: int, threads: int):
        self.index = index
        parent, child = ctx.Pipe(duplex=True)
        self.conn = parent
        self.proc = ctx.Process(target=worker_main, args=(child, resolution, threads), daemon=True,
                                name=f"libero-eval-worker-{index}")
        with worker_environment(threads):  # its share of the cores for llvmpipe, OpenMP, BLAS (cpu_share.py)
            self.proc.start()
        child.close()
        self.task: TaskInfo | None = None
        self.job: Job | None = None
        self.last_activity = time.monotonic()
        self.aborting = False

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(timeout=10)
        self.conn.close()


class WorkerPool:
    """Workers that stay up across ``run`` calls (and policies), so environments are built once."""

    def __init__(self, options: RunnerOptions):
        self.options = options
        share_cores_with_workers(options.workers)
        self._ctx = mp.get_context("spawn")
        self.threads = threads_per_worker(options.workers, options.worker_threads)
        self.workers = [_Worker(self._ctx, i, options.resolution, self.threads) for i in range(options.workers)]
        self.stats = RunStats()

    @property
    def pids(self) -> list[int | None]:
        return [w.proc.pid for w in self.workers]

    def close(self) -> None:
        for w in self.workers:
            try:
                w.conn.send(("stop",))
            except (OSError, ValueError):
                pass
        for w in self.workers:
            w.proc.join(timeout=15)
            w.kill()

    def terminate(self) -> None:
        """Kill every worker at once (an interrupted job: their unfinished episodes are not recorded)."""
        for w in self.workers:
            w.kill()

    def __enter__(self) -> "WorkerPool":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ scheduling
    def _pick(self, w: _Worker, queue: deque[Job]) -> Job | None:
        """Same task as the worker's environment first; else the task fewest workers are on."""
        if not queue:
            return None
        for job in queue:
            if job.task == w.task:
                queue.remove(job)
                return job
        busy: dict[TaskInfo, int] = {}
        for other in self.workers:
            if other is not w and other.task is not None:
                busy[other.task] = busy.get(other.task, 0) + 1
        best = min(queue, key=lambda j: busy.get(j.task, 0))
        queue.remove(best)
        return best

    def _dispatch(self, w: _Worker, job: Job, lp: LoadedPolicy | None = None) -> None:
        policy = lp.policy if lp is not None else None
        options = {
            "gripper_convention": self.options.gripper_convention,
            "proprio_rotation": self.options.proprio_rotation,
            "video_path": job.video_path,
            "render_every_step": self.options.render_every_step,
            # what the policy declares it needs (a scripted expert: ground truth, no cameras)
            "privileged": bool(getattr(policy, "needs_privileged_state", False)),
            "cameras": bool(getattr(policy, "needs_images", True)),
        }
        w.job, w.task, w.aborting = job, job.task, False
        w.last_activity = time.monotonic()
        w.conn.send(("episode", job.key, job.spec.__dict__, job.task.__dict__, options))

    def _record(self, lp: LoadedPolicy, job: Job, outcome: dict[str, Any] | None, error: str | None,
                retries: int, pid: int | None) -> dict[str, Any]:
        return episode_record(lp, job.spec, job.task, self.options, outcome, error, retries, pid)

    # ------------------------------------------------------------------ main loop
    def run(
        self,
        lp: LoadedPolicy,
        jobs: list[Job],
        on_record: Callable[[dict[str, Any]], None],
        progress: bool = True,
    ) -> RunStats:
        """Run ``jobs`` with policy ``lp``; ``on_record`` gets each record as its episode ends."""
        run = _PoolRun(self, lp, jobs, on_record, progress)
        t_start = time.perf_counter()
        try:
            while run.queue or any(w.job is not None for w in self.workers):
                self._dispatch_idle(run)
                pending = self._gather(run)
                if pending:
                    self._answer(run, pending)
                self._check_health(run, pending)
        finally:
            run.stats.wall_s = time.perf_counter() - t_start
            run.close()
        self._accumulate(run.stats)
        return run.stats

    def _dispatch_idle(self, run: "_PoolRun") -> None:
        """Give every idle worker the next episode (its own task first)."""
        for w in list(self.workers):
            if w.job is None and run.queue:
                job = self._pick(w, run.queue)
                if job is not None:
                    self._dispatch(w, job, run.lp)

    def _gather(self, run: "_PoolRun") -> dict[int, tuple[_Worker, ObsRequest]]:
        """The workers waiting for a chunk: whoever asks within 0.5 s, then whatever else is already
        waiting, then (``batch_wait_s`` > 0) busy workers that ask before the deadline."""
        pending: dict[int, tuple[_Worker, ObsRequest]] = {}
        self._collect(0.5, pending, run)
        if not pending:
            return pending
        self._collect(0.0, pending, run)
        deadline = time.monotonic() + self.options.batch_wait_s
        while self.options.batch_wait_s > 0:
            busy = [w for w in self.workers if w.job is not None and not w.aborting and id(w) not in pending]
            left = deadline - time.monotonic()
            if not busy or left <= 0:
                break
            self._collect(left, pending, run)
        return pending

    def _check_health(self, run: "_PoolRun", pending: dict) -> None:
        """A busy worker whose process died, or that has been silent too long, has failed."""
        now = time.monotonic()
        for w in list(self.workers):
            if w.job is not None and id(w) not in pending and not w.proc.is_alive():
                run.fail(w, f"worker process exited with code {w.proc.exitcode}")
            elif w.job is not None and now - w.last_activity > self.options.worker_timeout_s:
                run.fail(w, f"no message for {self.options.worker_timeout_s:.0f} s (hung)")

    def _restart(self, w: _Worker) -> None:
        w.kill()
        self.workers[self.workers.index(w)] = _Worker(self._ctx, w.index, self.options.resolution, self.threads)

    def _collect(self, timeout: float, pending: dict, run: "_PoolRun") -> None:
        by_conn = {w.conn: w for w in self.workers if not w.conn.closed}
        for conn in wait(list(by_conn), timeout=timeout):
            w = by_conn[conn]
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                run.fail(w, f"worker pipe closed (exit code {w.proc.exitcode})")
                continue
            w.last_activity = time.monotonic()
            kind = msg[0]
            if kind == "obs" and w.job is not None and not w.aborting:
                pending[id(w)] = (w, msg[2])
            elif kind == "result" and w.job is not None:
                job, w.job = w.job, None
                run.emit(self._record(run.lp, job, msg[2], None, run.attempts.get(job.key, 0), w.proc.pid))
            elif kind == "aborted":
                w.job, w.aborting = None, False
            elif kind == "error":
                run.fail(w, msg[2])

    def _answer(self, run: "_PoolRun", pending: dict) -> None:
        items, stats = list(pending.values()), run.stats
        t0 = time.perf_counter()
        answers = predict_chunks(run.lp.policy, [r for _, r in items], self.options.policy_batching)
        stats.policy_s += time.perf_counter() - t0
        stats.policy_calls += 1 if self.options.policy_batching == "batched" else len(items)
        stats.batch_items += len(items)
        stats.answer_rounds += 1
        for (w, _), (chunk, error) in zip(items, answers):
            if w not in self.workers or w.job is None:  # restarted meanwhile; its episode was requeued
                continue
            if error is None:
                w.conn.send(("action", chunk))
            else:
                job = w.job
                run.emit(self._record(run.lp, job, None, error, run.attempts.get(job.key, 0), w.proc.pid))
                w.aborting = True
                w.conn.send(("abort", error))

    def _accumulate(self, s: RunStats) -> None:
        for k, v in s.__dict__.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                setattr(self.stats, k, getattr(self.stats, k) + v)


class _PoolRun:
    """One ``WorkerPool.run``: its queue, the attempts per episode, its statistics and progress bar."""

    def __init__(self, pool: WorkerPool, lp: LoadedPolicy, jobs: list[Job],
                 on_record: Callable[[dict[str, Any]], None], progress: bool):
        self.pool, self.lp, self.on_record = pool, lp, on_record
        self.stats = RunStats()
        self.queue: deque[Job] = deque(jobs)
        self.attempts: dict[tuple, int] = {}
        self.bar = None
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=len(jobs), desc=f"eval {lp.policy_id}", unit="ep", dynamic_ncols=True)

    def emit(self, rec: dict[str, Any]) -> None:
        """Hand a finished episode's record on and count it."""
        self.on_record(rec)
        stats = self.stats
        stats.episodes += 1
        if rec["error"] is not None:
            stats.crashes += 1
            stats.first_error = stats.first_error or rec["error"]
        else:
            stats.successes += int(bool(rec["success"]))
            stats.policy_steps += int(rec["steps"])
            stats.wait_steps += NUM_WAIT_STEPS
            stats.reset_s += rec.get("timing", {}).get("reset_s", 0.0)
            stats.step_s += rec.get("timing", {}).get("step_s", 0.0)
        if self.bar is not None:
            done = stats.episodes - stats.crashes
            rate = 100.0 * stats.successes / done if done else 0.0
            self.bar.set_postfix_str(f"success {stats.successes}/{done} ({rate:.1f}%), crashes {stats.crashes}")
            self.bar.update(1)

    def fail(self, w: _Worker, reason: str) -> None:
        """Restart a failed worker; retry its episode once, then record a crash."""
        job, pid = w.job, w.proc.pid
        self.pool._restart(w)
        self.stats.worker_restarts += 1
        if job is None or w.aborting:
            return
        n = self.attempts.get(job.key, 0) + 1
        self.attempts[job.key] = n
        if n <= self.pool.options.max_retries:
            log.warning("worker %s failed on %s (%s); retrying", pid, job.key, reason.splitlines()[-1][:200])
            self.stats.retries += 1
            self.queue.appendleft(job)
        else:
            self.emit(self.pool._record(self.lp, job, None, f"worker failed: {reason}", n - 1, pid))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
