import runpy, sys, torch
import vla_lie_head.study.model as M
orig = M.StatePolicy.__init__
def patched(self, *a, **k):
    orig(self, *a, **k)
    if hasattr(self.head, "denoiser"):
        self.head.denoiser.feature_proj[0] = torch.nn.Identity()
M.StatePolicy.__init__ = patched
sys.argv = ["diag.py"] + sys.argv[1:]
runpy.run_path("/tmp/pilot/diag.py", run_name="__main__")
