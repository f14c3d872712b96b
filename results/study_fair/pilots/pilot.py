"""Pilot: one (task, head, seed) with configs/study.yaml (+ overrides), printing the key metrics."""
import sys, json, time, torch
torch.set_num_threads(1)
from vla_lie_head.study.config import load_study_config
from vla_lie_head.study.runner import head_settings, effective_configs
from vla_lie_head.study.train import train_run
from vla_lie_head.study.evaluate import evaluate_policy, make_test_set
task_name, head, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
cfg = load_study_config("configs/study.yaml", sys.argv[4:])
train, ev, _, _ = effective_configs(cfg, False)
task = cfg.task_configs.build(task_name)
t0 = time.perf_counter()
policy, curve = train_run(task, head, seed, train, head_settings(cfg, task_name))
m = evaluate_policy(policy, task, make_test_set(task, ev), ev, seed)
keys = ["energy_distance", "coverage", "mode_weight_error", "precision", "off_mode_fraction"]
out = {k: round(m[k], 4) for k in keys}
out["stoch"] = {k: round(m["stochastic"][k], 4) for k in keys} if "stochastic" in m else None
out["val_last"] = [round(c["val_energy"], 4) for c in curve[-5:]]
out["sampler"] = getattr(policy, "sampler_settings", {})
out["seconds"] = round(time.perf_counter() - t0, 1)
print(task_name, head, seed, " ".join(sys.argv[4:]), json.dumps(out), flush=True)
