import sys, time, numpy as np, torch
torch.set_num_threads(1)
from vla_lie_head.study.config import load_study_config
from vla_lie_head.study.runner import _floor_metrics, _exact_sampler_metrics, effective_configs
from vla_lie_head.study.evaluate import make_test_set, evaluate_truth
cfg = load_study_config("configs/study.yaml", sys.argv[2:])
train, ev, _, _ = effective_configs(cfg, False)
task = cfg.task_configs.build(sys.argv[1]); test = make_test_set(task, ev)
t = evaluate_truth(task, test, ev); print("truth", round(t["energy_distance"],4), round(t["mode_weight_error"],4))
if sys.argv[1] == "delta":
    e = _exact_sampler_metrics(cfg, task, test, train, ev); print("exact", round(e["energy_distance"],4), round(e["mode_weight_error"],4), round(e["precision"],4))
for h in cfg.heads:
    t0=time.time(); f = _floor_metrics(cfg, False, task, test, h, lambda m: None)
    print(h, {k: round(f[k],4) for k in ("energy_distance","mode_weight_error","precision","coverage")}, f.get("sampler_settings"), round(time.time()-t0), flush=True)
