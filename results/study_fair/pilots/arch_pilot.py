"""Pilot: swap the score heads' ChunkDenoiser body (monkeypatch), then run pilot.py's logic. ARCH env: adaln | mlp."""
import os, sys, runpy, torch
from torch import nn
import vla_lie_head.heads.layers as L
import vla_lie_head.heads.score as S
ARCH = os.environ["ARCH"]

class AdaBlock(nn.Module):
    def __init__(self, w, heads, ratio):
        super().__init__()
        self.ln1 = nn.LayerNorm(w, elementwise_affine=False); self.ln2 = nn.LayerNorm(w, elementwise_affine=False)
        self.attn = nn.MultiheadAttention(w, heads, batch_first=True)
        self.mlp = nn.Sequential(nn.Linear(w, int(ratio * w)), nn.GELU(), nn.Linear(int(ratio * w), w))
        self.mod = nn.Linear(w, 6 * w); nn.init.zeros_(self.mod.weight); nn.init.zeros_(self.mod.bias)
    def forward(self, x, c):
        s1, b1, g1, s2, b2, g2 = self.mod(nn.functional.silu(c)).chunk(6, -1)
        h = self.ln1(x) * (1 + s1) + b1
        x = x + (1 + g1) * self.attn(h, h, h, need_weights=False)[0]
        h = self.ln2(x) * (1 + s2) + b2
        return x + (1 + g2) * self.mlp(h)

class Den(L.ChunkDenoiser):
    def __init__(self, feature_dim, chunk_size, width, num_layers, heads, ratio, ned, twist_dim=6, input_dim=None):
        super().__init__(feature_dim, chunk_size, width, num_layers, heads, ratio, ned, twist_dim, input_dim)
        self.H, self.D, self.Din = chunk_size, twist_dim, (twist_dim if input_dim is None else input_dim)
        if ARCH == "adaln":
            self.blocks = nn.ModuleList(AdaBlock(width, heads, ratio) for _ in range(num_layers))
        else:
            hid = int(os.environ.get("HID", 256))
            self.mlpnet = L.MLPResNet(int(os.environ.get("BLOCKS", 3)), chunk_size * (width + self.Din) + width, hid, chunk_size * twist_dim)
            nn.init.zeros_(self.mlpnet.fc2.weight); nn.init.zeros_(self.mlpnet.fc2.bias)
        del self.mixer
    def forward(self, cond, x_in, c_noise):
        noise = self.noise_embed(self.noise_fourier(c_noise).to(cond.dtype))
        if ARCH == "adaln":
            c = cond + noise[:, None, :]
            x = cond + self.step_in(x_in) + noise[:, None, :]
            for b in self.blocks:
                x = b(x, c)
            return self.out(self.norm_out(x))
        B = x_in.shape[0]
        inp = torch.cat([cond.reshape(B, -1), x_in.reshape(B, -1), noise], -1)
        return self.mlpnet(inp).reshape(B, self.H, self.D)

S.ChunkDenoiser = Den
sys.argv = ["pilot.py"] + sys.argv[1:]
runpy.run_path("results/study_fair/pilots/pilot.py", run_name="__main__")
