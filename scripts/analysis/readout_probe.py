"""Can a learned readout of the history count a repeated task's progress on demonstrations? (docs/results.md,
"A readout that can sum")

demo_progress_probe.py fits linear probes on hand-made features. This one trains two small readouts end to end
(torch, Adam, 1 500 steps of 32 demonstrations, cross-entropy on the subgoals done at every frame, every 5th
demonstration held out), both reading the standardised frame embeddings with σ_clip = 0.1 training noise as the
Recap Compressor does, neither given the time:

- mean: the current frame plus the running mean of a learned projection of the history (what an attention
  average can form);
- sum:  the current frame plus 0.25 · the running sum of ReLU(W (x_j − x_{j−1})), bias-free (recap.change_sum).

Prints the share of held-out frames whose predicted count is right, without noise.

    /usr/bin/python3 scripts/analysis/readout_probe.py runs/pause/ux/data/bowl_x3.hdf5 [more.hdf5 ...]
"""
import sys

import h5py
import numpy as np
import torch

from safetensors_np import load

SIGMA, STEPS, WIDTH = 0.1, 1500, 128


def demonstrations(path):
    """Standardised embeddings [T, D] and subgoals done [T] per demonstration."""
    emb, _ = load(path[:-len(".hdf5")] + ".embeddings.safetensors")
    f = h5py.File(path, "r")
    names = sorted(f["data"].keys(), key=lambda s: int(s.split("_")[1]))
    x = [emb[n].astype(np.float32) for n in names]
    allx = np.concatenate(x)
    mu, sd = allx.mean(0), allx.std(0) + 1e-6
    return ([torch.tensor((e - mu) / sd) for e in x],
            [torch.tensor(f[f"data/{n}/subgoal_progress"][:], dtype=torch.long) for n in names])


def pad(seqs):
    """Right-padded [B, T, ...] and mask [B, T]."""
    T = max(len(s) for s in seqs)
    out = torch.zeros((len(seqs), T) + tuple(seqs[0].shape[1:]), dtype=seqs[0].dtype)
    mask = torch.zeros(len(seqs), T, dtype=torch.bool)
    for i, s in enumerate(seqs):
        out[i, :len(s)] = s
        mask[i, :len(s)] = True
    return out, mask


class Readout(torch.nn.Module):
    def __init__(self, kind, d_in, classes):
        super().__init__()
        self.kind = kind
        self.history = torch.nn.Linear(d_in, WIDTH, bias=kind != "sum")
        self.current = torch.nn.Linear(d_in, WIDTH)
        self.out = torch.nn.Sequential(torch.nn.GELU(), torch.nn.Linear(WIDTH, classes))

    def forward(self, x, mask):
        """x [B, T, D], mask [B, T] -> logits [B, T, classes] at every prefix."""
        m = mask.float().unsqueeze(-1)
        if self.kind == "sum":
            change = torch.zeros_like(x)
            change[:, 1:] = x[:, 1:] - x[:, :-1]
            pair = torch.zeros_like(m)
            pair[:, 1:] = m[:, 1:] * m[:, :-1]
            summary = 0.25 * torch.cumsum(torch.relu(self.history(change)) * pair, 1)
        else:
            summary = torch.cumsum(self.history(x) * m, 1) / torch.cumsum(m, 1).clamp(min=1)
        return self.out(summary + self.current(x))


def accuracy(path, kind):
    x, y = demonstrations(path)
    train = [i for i in range(len(x)) if i % 5 != 4]
    held = [i for i in range(len(x)) if i % 5 == 4]
    xt, mt = pad([x[i] for i in train])
    yt, _ = pad([y[i] for i in train])
    xh, mh = pad([x[i] for i in held])
    yh, _ = pad([y[i] for i in held])
    torch.manual_seed(0)
    net = Readout(kind, xt.shape[-1], int(max(p.max() for p in y)) + 1)
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in range(STEPS):
        b = torch.randint(0, len(train), (32,))
        logits = net(xt[b] + SIGMA * torch.randn_like(xt[b]), mt[b])
        loss = torch.nn.functional.cross_entropy(logits[mt[b]], yt[b][mt[b]])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return (net(xh, mh).argmax(-1)[mh] == yh[mh]).float().mean().item()


for path in sys.argv[1:]:
    for kind in ("mean", "sum"):
        print(f"{path}  {kind:4s} readout: held-out frames with the right count {accuracy(path, kind):.3f}", flush=True)
