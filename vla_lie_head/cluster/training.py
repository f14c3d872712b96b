"""``vla-finetune --cluster slurm``: one Slurm job whose every task starts ``accelerate launch`` on its node.

The rendezvous comes from Slurm (through ``submitit.JobEnvironment``): the main node is the job's first
host, a task's machine rank is its global rank, the processes are ``tasks x processes per task`` (GPUs per
node, or one CPU process). One task per node is the real layout; ``cluster.tasks_per_node: 2`` makes one
node stand in for two (the tests).

Preemption. SIGTERM (what Slurm sends before it kills a job) and SIGUSR1 (what the job asks for ahead of its
time limit: ``--signal=USR1@<s>``, submitit's timeout signal here) reach every process of the job: the
trainers write a checkpoint of their last step and exit (``training.stop_signals``), the launchers ignore
SIGUSR1 and pass SIGTERM on as they do. Task 0 then requeues the job (``scontrol requeue``, at most
``cluster.max_requeues`` times; on SIGUSR1 submitit's own handler does it through :meth:`TrainingJob.checkpoint`),
and the job, started again, resumes from the newest checkpoint. A job with a checkpoint always resumes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from .config import ClusterConfig
from .slurm import LOG_DIR, job_states, make_executor, require_submitit

MODULE = "vla_lie_head.cli.finetune"
JOB_FILE = "job.json"  # <run_dir>/slurm/job.json: the submitted job's id (a rerun reports on it)
PREEMPT_SIGNAL = "USR1"  # submitit's timeout/preemption signal for these jobs (its default USR2 would kill trainers)


def rendezvous(hostnames: list[str], rank: int, tasks: int, procs_per_task: int, port: int,
               with_config: bool = False) -> list[str]:
    """``accelerate launch`` options for machine ``rank`` of ``tasks``, ``procs_per_task`` processes each
    (without an accelerate config file, also the two values it would otherwise print a notice about; the
    trainer sets its mixed precision itself)."""
    total = tasks * procs_per_task
    opts = ["--num_machines", str(tasks), "--machine_rank", str(rank), "--num_processes", str(total),
            "--main_process_ip", hostnames[0], "--main_process_port", str(port), "--rdzv_backend", "static",
            "--same_network"]
    if not with_config:
        opts += ["--dynamo_backend", "no", "--mixed_precision", "no"]
    return (["--multi_gpu"] if total > 1 and not with_config else []) + opts


def _ignore_usr1() -> None:  # in the launcher: SIGUSR1 is for the trainers (they set their own handler)
    signal.signal(signal.SIGUSR1, signal.SIG_IGN)


@dataclass
class TrainingJob:
    """What each task of the job runs (pickled by submitit): the launcher with this task's rendezvous."""

    args: list[str]  # the command's own arguments, --cluster options removed
    run_dir: str
    procs_per_task: int
    max_requeues: int
    accelerate_config: str | None = None

    def __call__(self) -> dict[str, Any]:
        from vla_lie_head.cli.front_end import accelerate_executable, launch_env
        from vla_lie_head.training.checkpoint import latest_checkpoint

        env = require_submitit().JobEnvironment()
        port = 20000 + (int(str(env.job_id).split("_")[0]) * 8 + _restarts()) % 20000  # a fresh one per start
        resume = ["--resume"] if latest_checkpoint(self.run_dir) is not None and "--resume" not in self.args else []
        cmd = [accelerate_executable(), "launch"]
        if self.accelerate_config:
            cmd += ["--config_file", self.accelerate_config]
        cmd += rendezvous(list(env.hostnames), env.global_rank, env.num_tasks, self.procs_per_task, port,
                          with_config=self.accelerate_config is not None)
        cmd += ["-m", MODULE, *self.args, *resume]
        print(f"[cluster] task {env.global_rank}/{env.num_tasks} on {env.hostname}: {' '.join(cmd)}", flush=True)
        noted: list[int] = []
        previous = {s: signal.signal(s, lambda signum, _f: noted.append(signum)) for s in (signal.SIGTERM,)}
        try:
            self._proc = subprocess.Popen(cmd, env=launch_env(), preexec_fn=_ignore_usr1)
            code = self._proc.wait()
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
        if code == 0:
            return {"run_dir": self.run_dir, "task": env.global_rank, "restarts": _restarts()}
        if noted and env.global_rank == 0:
            self._requeue(signal.Signals(noted[0]).name)
        if noted:
            sys.exit(-1)  # no result: the job is requeued (or task 0 raised why not)
        raise RuntimeError(f"the launcher on {env.hostname} exited with code {code}; see this task's log")

    def _requeue(self, why: str) -> None:
        restarts = _restarts()
        if restarts >= self.max_requeues:
            raise RuntimeError(f"stopped by {why} after {restarts} requeues (cluster.max_requeues); rerun the "
                               "same command with --resume to continue from the checkpoint")
        job_id = os.environ.get("SLURM_JOB_ID", "")
        print(f"[cluster] stopped by {why}: requeueing job {job_id} ({restarts + 1} of {self.max_requeues})",
              flush=True)
        subprocess.run(["scontrol", "requeue", job_id], check=True, timeout=60)
        time.sleep(60)  # Slurm ends this job now; nothing more to do here

    def checkpoint(self, *args: Any, **kwargs: Any):
        """submitit's SIGUSR1 handler (task 0): wait until the trainers have saved, then have it requeued."""
        proc = getattr(self, "_proc", None)
        if proc is not None:
            try:
                proc.wait(timeout=300)
            except subprocess.TimeoutExpired:
                pass
        return require_submitit().helpers.DelayedSubmission(TrainingJob(**asdict(self)))


def _restarts() -> int:
    return int(os.environ.get("SLURM_RESTART_COUNT", "0") or 0)


def submit_training(cc: ClusterConfig, args: list[str], run_dir: Path, accelerate_config: str | None,
                    say=print) -> Any:
    """Submit the job (logs in ``<run_dir>/slurm/<job id>/``) and return submitit's job object."""
    os.environ.setdefault("SUBMITIT_PREEMPT_SIGNAL", PREEMPT_SIGNAL)  # read by submitit here and in the job
    procs = max(1, cc.gpus_per_task)
    tasks_per_node = cc.tasks_per_node
    folder = run_dir / LOG_DIR
    ex = make_executor(cc, folder, f"vla-finetune-{run_dir.name}", cpus_per_task=max(1, 4 * cc.gpus_per_task),
                       nodes=cc.nodes, tasks_per_node=tasks_per_node)
    ex.update_parameters(slurm_additional_parameters={**cc.slurm_parameters, "requeue": True})
    job = ex.submit(TrainingJob(list(args), str(run_dir), procs, cc.max_requeues, accelerate_config))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / JOB_FILE).write_text(json.dumps({"job_id": job.job_id, "nodes": cc.nodes,
                                               "tasks_per_node": tasks_per_node, "processes_per_task": procs}))
    say(f"[cluster] submitted training job {job.job_id}: {cc.nodes} node(s) x {tasks_per_node} launcher(s) x "
        f"{procs} process(es); logs in {folder / job.job_id}")
    return job


def wait_for_training(job: Any, run_dir: Path, poll_s: float, say=print) -> int:
    """Follow the job (requeues included) until it ends; 0 if it finished, 1 if it failed (says why)."""
    from vla_lie_head.training.metrics_log import read_metrics

    last = ""
    while True:
        (state,) = job_states([job])
        steps = [r["step"] for r in read_metrics(run_dir) if r.get("split") == "train"]
        line = f"[cluster] job {job.job_id}: {state.state}, step {steps[-1] if steps else 0}"
        if line != last:
            say(line)
            last = line
        if state.state == "finished":
            return 0
        if state.state == "failed":
            say(f"[cluster] job {job.job_id} failed: {state.detail} (log: {state.log})")
            return 1
        time.sleep(poll_s)
