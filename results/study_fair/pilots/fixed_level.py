"""Diagnostic: train euclidean delta with the noise level fixed at S (env), then measure the clean-estimate error there."""
import os, sys, math, json, torch
torch.set_num_threads(1)
import vla_lie_head.heads.score as S
from vla_lie_head.study.config import load_study_config
from vla_lie_head.study.runner import head_settings, effective_configs
from vla_lie_head.study.train import train_run
from vla_lie_head.study import diagnose as D
LEVEL = float(os.environ.get("S", 0.4))
orig = S.ScoreMatchingHead.draw_training_noise
def fixed(self, actions, generator=None):
    t, z = orig(self, actions, generator)
    c = self.cfg
    if LEVEL > 0:
        t = torch.full_like(t, math.log(LEVEL / c.sigma_min) / math.log(c.sigma_max / c.sigma_min))
    return t, z
S.ScoreMatchingHead.draw_training_noise = fixed
cfg = load_study_config("configs/study.yaml", sys.argv[1:])
train, ev, _, _ = effective_configs(cfg, False)
task = cfg.task_configs.build("delta")
policy, curve = train_run(task, "euclidean", 0, train, head_settings(cfg, "delta"))
scenes, _ = D.scenes_for(task, 256, 5)
with torch.no_grad():
    cond = policy.head.encode(policy.encoder(torch.as_tensor(scenes.obs)))
rows = D.level_errors(lambda x, t: policy.head.denoise(cond, x, t), task, 256, levels=(0.1, 0.2, 0.4, 0.7),
                      sigma_min=policy.head.cfg.sigma_min, sigma_max=policy.head.cfg.sigma_max)
print("fixed", LEVEL, sys.argv[1:], [{k: round(v, 4) for k, v in r.items()} for r in rows], flush=True)
