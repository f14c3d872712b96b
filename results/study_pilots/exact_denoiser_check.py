"""Exact denoiser of delta's true distribution through the head's sampler -> the study metrics."""
import numpy as np, torch
from vla_lie_head.geometry import build_geometry
from vla_lie_head.heads.samplers import sample
from vla_lie_head.heads.schedules import build_schedule
from vla_lie_head.heads.targets import state_statistics
from vla_lie_head.study.task_delta import DeltaTask
from vla_lie_head.study.evaluate import EvalConfig, make_test_set, sample_metrics
torch.set_num_threads(1)
task = DeltaTask(); c = task.cfg
test = make_test_set(task, EvalConfig(test_scenes=64, test_truth=32, num_samples=24))
geo = build_geometry('euclidean', rot_scale=0.5)
rng = np.random.default_rng(0)
pool = task.draw_scenes(16384, rng); acts = task.sample_truth(pool, 1, rng)[:, 0]
st = state_statistics(geo, torch.as_tensor(acts), 'delta')
modes = test.scenes.params['modes']; w = test.scenes.params['weights']  # (N,2,6) twist (omega,v)
M = 24; N = len(modes)
m = torch.as_tensor(np.repeat(np.repeat(modes[:, None], M, 1).reshape(N * M, 2, 1, 6), 8, 2))  # (B,2,H,6)
logw = torch.as_tensor(np.log(np.repeat(w, M, 0)))  # (B,2)
j2 = torch.as_tensor(np.r_[[c.jitter_rot] * 3, [c.jitter_trans] * 3] ** 2)
def denoise(x, t, sched):
    _, s = sched.coefficients(t.double()); s = s[:, None, None].double(); x = x.double()
    v = j2 + s ** 2  # (B,1,6)
    ll = -0.5 * (((x[:, None] - m) ** 2) / v[:, None]).sum((2, 3)) - 0.5 * torch.log(v).sum((1, 2))[:, None] * 8
    r = torch.softmax(ll + logw, -1)  # (B,2)
    x0 = (r[:, :, None, None] * (m + j2 / v[:, None] * (x[:, None] - m))).sum(1)
    return ((x - x0) / s).float()
for smin, smax, K in [(0.02, 1.0, 10), (0.002, 1.0, 10), (0.02, 1.0, 50), (0.002, 1.0, 50)]:
    sched = build_schedule('ve', smin, smax)
    for eta in (0.0, 1.0):
        x0, _ = sample(geo, sched, lambda x, t: denoise(x, t, sched), (N * M, 8, 6), num_steps=K, eta=eta,
                       generator=torch.Generator().manual_seed(1), prior_mean=torch.as_tensor(st.mean, dtype=torch.float32),
                       prior_std=torch.as_tensor(st.std, dtype=torch.float32))
        a = geo.state_to_action(x0).clamp(-1, 1).double().numpy()
        a = np.concatenate([a, -np.ones(a.shape[:-1] + (1,))], -1).reshape(N, M, 8, 7)
        mm = sample_metrics(task, test, a)
        print(smin, smax, K, eta, {k: round(mm[k], 4) for k in ('energy_distance', 'precision', 'coverage', 'mode_weight_error', 'rotation_error_deg')})
print('truth', {k: round(v, 4) for k, v in sample_metrics(task, test, test.reference).items()})
