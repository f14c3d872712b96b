"""Does the trained denoiser use the observation? z-MSE at fixed levels: true obs vs shuffled obs vs exact."""
import sys, json, time, torch, numpy as np
torch.set_num_threads(1)
from vla_lie_head.study.config import load_study_config
from vla_lie_head.study.runner import head_settings, effective_configs
from vla_lie_head.study.train import train_run
from vla_lie_head.study.evaluate import evaluate_policy, make_test_set
from vla_lie_head.study.exact import delta_exact_denoiser
from vla_lie_head.heads.schedules import forward_noise
from vla_lie_head.heads.targets import target_to_state
head, steps = sys.argv[1], int(sys.argv[2])
cfg = load_study_config("configs/study.yaml", [f"train.steps={steps}"] + sys.argv[3:])
train, ev, _, _ = effective_configs(cfg, False)
task = cfg.task_configs.build("delta")
t0 = time.perf_counter()
policy, curve = train_run(task, head, 0, train, head_settings(cfg, "delta"))
h = policy.head
test = make_test_set(task, ev)
rng = np.random.default_rng(5)
sc = test.scenes
acts = torch.as_tensor(test.truth[:, 0], dtype=torch.float32)
x0 = target_to_state(h.geometry, acts, "delta")
obs = torch.as_tensor(sc.obs)
perm = torch.randperm(obs.shape[0], generator=torch.Generator().manual_seed(0))
exact = delta_exact_denoiser(task, sc, 1, h.schedule) if head == "euclidean" else None
res = {}
with torch.no_grad():
    for s_val in [0.03, 0.1, 0.3, 0.6, 1.0]:
        t = torch.full((obs.shape[0],), (np.log(s_val) - np.log(h.schedule.sigma_min)) / (np.log(h.schedule.sigma_max) - np.log(h.schedule.sigma_min)), dtype=torch.float32)
        g = torch.Generator().manual_seed(1); z = torch.randn(x0.shape, generator=g)
        xt = forward_noise(h.geometry, h.schedule, x0, z, t)
        zt = h.denoise(h.encode(policy.encoder(obs)), xt, t); zs = h.denoise(h.encode(policy.encoder(obs[perm])), xt, t)
        row = {"true_obs": float(((zt - z) ** 2).mean()), "shuffled_obs": float(((zs - z) ** 2).mean())}
        if exact is not None:
            row["exact"] = float(((exact(xt.double(), t.double()).float() - z) ** 2).mean())
        res[s_val] = {k: round(v, 4) for k, v in row.items()}
m = evaluate_policy(policy, task, test, ev, 0)
print(head, steps, sys.argv[3:], json.dumps(res), "ED", round(m["energy_distance"], 4), "cov", round(m["coverage"], 4), "mwe", round(m["mode_weight_error"], 4), "prec", round(m["precision"], 4), "sec", round(time.perf_counter() - t0), flush=True)
