"""What a run of the worker pool produces: one record per episode, and the run's statistics."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any

from .env import EpisodeSpec
from .identity import job_identity
from .policies import LoadedPolicy
from .suites import TaskInfo


def episode_record(lp: LoadedPolicy, s: EpisodeSpec, task: TaskInfo, options: Any, outcome: dict[str, Any] | None,
                   error: str | None, retries: int, pid: int | None) -> dict[str, Any]:
    """The line of ``episodes.jsonl`` for one episode: its ids, what it ran with (``identity.IDENTITY_FIELDS``:
    the policy's fingerprint, the protocol's settings, the harness version), its outcome."""
    rec: dict[str, Any] = {
        "policy_id": lp.policy_id, "group": lp.group, "training_seed": lp.training_seed,
        "policy_source": lp.source, "eval_seed": s.eval_seed, "suite": s.suite, "task_id": s.task_id,
        "task_name": task.name, "instruction": task.language, "trial": s.trial,
        "max_steps": s.max_steps, "env_seed": s.env_seed, **job_identity(lp.fingerprint, options),
        "retries": retries, "worker_pid": pid,
        "finished_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "success": None, "steps": None, "seconds": None, "error": error,
    }
    if outcome is not None:
        rec.update(outcome)
    return rec


@dataclass
class RunStats:
    episodes: int = 0
    crashes: int = 0
    successes: int = 0
    policy_steps: int = 0
    wait_steps: int = 0
    wall_s: float = 0.0
    policy_s: float = 0.0
    policy_calls: int = 0
    batch_items: int = 0
    answer_rounds: int = 0  # times the waiting workers were answered (together)
    worker_restarts: int = 0
    retries: int = 0
    reset_s: float = 0.0
    step_s: float = 0.0
    first_error: str | None = None  # the first crash's message (a run where every episode crashed shows it)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        steps = self.policy_steps + self.wait_steps
        d["steps_per_s"] = steps / self.wall_s if self.wall_s > 0 else None
        d["mean_batch"] = self.batch_items / self.policy_calls if self.policy_calls else None
        d["mean_waiting"] = self.batch_items / self.answer_rounds if self.answer_rounds else None
        d["policy_share"] = self.policy_s / self.wall_s if self.wall_s > 0 else None
        d["policy_s_per_step"] = self.policy_s / self.policy_steps if self.policy_steps else None
        return d
