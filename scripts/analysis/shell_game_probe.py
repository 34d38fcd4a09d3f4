"""Is the toy's final cup readable from what the memory sees? Supervised probes on shell-game demonstrations
(docs/results.md, "Where the shell game's information is lost").

The policy's memory reads the frame encoder's per-frame embeddings x_t. If a probe trained *directly* on the answer
cannot read the toy's final slot from the embeddings of the scripted phase (the reveal and the swaps, before the
robot moves), no memory trained through the action loss can; if a sequential probe can but an attention pooling
over the same frames (a Perceiver like the Recap Compressor) cannot, the memory's architecture is the limit; if
both can, the limit is the training signal. Probes, each trained on the training demos, chosen on the validation
demos by epoch, scored on the test demos (accuracy; chance is the share of the most common slot):

- last:      a linear classifier on the last scripted frame's embedding (the cups look alike: near chance);
- gru:       a GRU over the scripted frames' embeddings;
- perceiver: K learned queries cross-attending over the embeddings plus sinusoidal time codes (L layers);
- pixels:    a small CNN per 32 x 32 frame, then a GRU (what the frames themselves hold, as an upper bound);
- first, first_pixels: a linear classifier on the first frame alone (the reveal, the toy in sight), on its
  embedding and on its 32 x 32 pixels.

`--target start` asks every probe for the toy's *first* slot instead: the first-frame probes show whether the
embedding shows where the toy is at all, the sequence probes whether they can carry a fact across the swaps.

The answer is the slot (0 left, 1 middle, 2 right) where the expert closes its gripper; the first slot is read off
the toy's yellow pixels in the first frame; the scripted phase ends at the first frame where the gripper has moved
(actions are ignored until then).

    memoryvam collect --task shell_game --episodes 1200 --resolution 64 --seed 777 --out D/shell.hdf5
    memoryvam embed --preset models/membench/full.toml --data D/shell.hdf5
    /usr/bin/python3 scripts/analysis/shell_game_probe.py D/shell.hdf5 [--probes first,perceiver,...]
        [--target answer|start|pair] [--swaps 1 [--toy-moved]] [--limit N] [--epochs 60] [--ahead K]

`--ahead K` first trains the perceiver without the answer, on the embedding's change K frames past the scripted
phase (the target of `recon.ahead`, docs/memory.md), and reads the answer off its prediction; `--probes ""` skips the
label-trained probes.
"""
import argparse
import math

import h5py
import numpy as np
import torch
import torch.nn as nn

from safetensors_np import load

ap = argparse.ArgumentParser()
ap.add_argument("dataset")
ap.add_argument("--probes", default="first,first_pixels,last,gru,perceiver,pixels")
ap.add_argument("--target", default="answer", choices=["answer", "start", "pair"],
                help="answer: the toy's final slot; start: its first slot (in sight in the first frame); pair: which "
                     "two slots swapped (one-swap demos only: {start, answer}, or the other two when they agree)")
ap.add_argument("--swaps", type=int, default=0, help="only the demos with this many swaps (0: all)")
ap.add_argument("--limit", type=int, default=0, help="use at most this many of those demos (0: all)")
ap.add_argument("--toy-moved", action="store_true",
                help="with --swaps 1: only the demos whose swap moved the toy's cup (answer != start), as in a shell "
                     "game whose swaps always move it")
ap.add_argument("--ahead", type=int, default=0,
                help="K > 0: also train the perceiver, without the answer, to predict the embedding's change K frames "
                     "past the scripted phase (x[cut-1+K] - x[cut-1], a delta reconstruction K steps ahead), then read "
                     "the answer off its prediction (nearest training-answer centroid)")
ap.add_argument("--epochs", type=int, default=60)
ap.add_argument("--seed", type=int, default=0)
args = ap.parse_args()
torch.manual_seed(args.seed)
np.random.seed(args.seed)
torch.set_num_threads(1)

# ---- Data: per demo the scripted frames, their embeddings, the answer and the number of swaps.
emb, meta = load(args.dataset[:-len(".hdf5")] + ".embeddings.safetensors")
f = h5py.File(args.dataset, "r")
names = sorted(f["data"].keys(), key=lambda s: int(s.split("_")[1]))
E, P, Y, S, Y0, F = [], [], [], [], [], []
for n in names:
    g = f[f"data/{n}"]
    ee = g["obs/ee_pos"][:]
    moved = np.nonzero(np.abs(ee - ee[0]).max(1) > 1e-5)[0]
    cut = int(moved[0])  # frames 0 .. cut-1 are the scene's own motion
    close = int(np.nonzero(g["actions"][:, 6] > 0)[0][0])
    y = ee[close, 1]
    E.append(emb[n][:cut].astype(np.float32))
    if args.ahead:
        F.append((emb[n][min(cut - 1 + args.ahead, len(emb[n]) - 1)] - emb[n][cut - 1]).astype(np.float32))
    if "pixels" in args.probes:
        rgb = g["obs/agentview_rgb"][:cut].astype(np.float32) / 127.5 - 1.0  # [T, 64, 64, 3]
        P.append(rgb.reshape(cut, 32, 2, 32, 2, 3).mean((2, 4)).transpose(0, 3, 1, 2))  # [T, 3, 32, 32]
    Y.append(0 if y < -0.075 else 2 if y > 0.075 else 1)
    first = g["obs/agentview_rgb"][0].astype(int)
    column = np.nonzero((first[..., 0] > 180) & (first[..., 1] > 140) & (first[..., 2] < 90))[1].mean()
    Y0.append(0 if column < 25 else 2 if column > 37 else 1)
    S.append(int(round((cut - 13) / 12)))
N = len(names)
Y, S, Y0 = np.array(Y), np.array(S), np.array(Y0)
lengths = np.array([len(e) for e in E])
T = lengths.max()
if (args.target == "pair" or args.toy_moved) and args.swaps != 1:
    raise SystemExit("--target pair and --toy-moved need --swaps 1")
order = np.random.RandomState(args.seed).permutation(N)
if args.swaps:
    order = order[S[order] == args.swaps]
if args.toy_moved:
    order = order[Y[order] != Y0[order]]
if args.limit:
    order = order[:args.limit]
n_test = n_val = len(order) // 6
test, val, train = order[:n_test], order[n_test:n_test + n_val], order[n_test + n_val:]
mu = np.concatenate([E[i] for i in train]).mean(0)
sd = np.concatenate([E[i] for i in train]).std(0) + 1e-6


def pad(seqs, shape):
    out = np.zeros((len(seqs), T) + shape, np.float32)
    for k, s in enumerate(seqs):
        out[k, :len(s)] = s
    return torch.from_numpy(out)


Xe = pad([(e - mu) / sd for e in E], (E[0].shape[1],))
Xp = pad(P, P[0].shape[1:]) if P else None
L = torch.from_numpy(lengths)

print(f"{N} demos, {len(order)} used (train {len(train)}, val {len(val)}, test {len(test)}); scripted frames {lengths.min()}-{T}; "
      f"encoder {meta.get('encoder', '?')}; answers left/middle/right {np.bincount(Y, minlength=3).tolist()}; "
      f"swaps 1/2/3 {np.bincount(S, minlength=4)[1:].tolist()}; first slots {np.bincount(Y0, minlength=3).tolist()}")



# ---- Probes.
class Last(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.out = nn.Linear(d, 3)

    def forward(self, x, lens):
        return self.out(x[torch.arange(len(x)), lens - 1])


class First(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.out = nn.Linear(d, 3)

    def forward(self, x, lens):
        return self.out(x[:, 0].reshape(len(x), -1))


class Gru(nn.Module):
    def __init__(self, d, frame=None, hidden=128):
        super().__init__()
        self.frame = frame or nn.Linear(d, hidden)
        self.gru = nn.GRU(hidden, hidden, batch_first=True)
        self.out = nn.Linear(hidden, 3)

    def forward(self, x, lens):
        B, t = x.shape[:2]
        z = self.frame(x.reshape((B * t,) + x.shape[2:])).reshape(B, t, -1)
        packed = nn.utils.rnn.pack_padded_sequence(z, lens, batch_first=True, enforce_sorted=False)
        _, h = self.gru(packed)
        return self.out(h[-1])


def sinusoid(t, d):
    pos = torch.arange(t, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, d, 2, dtype=torch.float32) * (-math.log(10000.0) / d))
    pe = torch.zeros(t, d)
    pe[:, 0::2], pe[:, 1::2] = torch.sin(pos * div), torch.cos(pos * div)
    return pe


class Perceiver(nn.Module):
    """K queries; each layer: queries attend over [queries; frames + time code], then an FFN (Flamingo's resampler)."""

    def __init__(self, d, width=128, queries=8, layers=2, heads=4, outputs=3):
        super().__init__()
        self.proj = nn.Linear(d, width)
        self.q = nn.Parameter(torch.randn(queries, width) * 0.02)
        self.attn = nn.ModuleList([nn.MultiheadAttention(width, heads, batch_first=True) for _ in range(layers)])
        self.norm_q = nn.ModuleList([nn.LayerNorm(width) for _ in range(layers)])
        self.norm_x = nn.ModuleList([nn.LayerNorm(width) for _ in range(layers)])
        self.ffn = nn.ModuleList([nn.Sequential(nn.LayerNorm(width), nn.Linear(width, 4 * width), nn.GELU(),
                                                nn.Linear(4 * width, width)) for _ in range(layers)])
        self.register_buffer("pe", sinusoid(T, width))
        self.out = nn.Linear(width, outputs)

    def forward(self, x, lens):
        B, t = x.shape[:2]
        frames = self.proj(x) + self.pe[:t]
        q = self.q.expand(B, -1, -1)
        pad_mask = torch.arange(t)[None, :] >= lens[:, None]
        for attn, nq, nx, ffn in zip(self.attn, self.norm_q, self.norm_x, self.ffn):
            kv = torch.cat([nq(q), nx(frames)], 1)
            mask = torch.cat([torch.zeros(B, q.shape[1], dtype=torch.bool), pad_mask], 1)
            q = q + attn(nq(q), kv, kv, key_padding_mask=mask, need_weights=False)[0]
            q = q + ffn(q)
        return self.out(q.mean(1))


def pixel_frame():
    return nn.Sequential(nn.Conv2d(3, 16, 3, 2, 1), nn.ReLU(), nn.Conv2d(16, 32, 3, 2, 1), nn.ReLU(),
                         nn.Conv2d(32, 32, 3, 2, 1), nn.ReLU(), nn.Flatten(), nn.Linear(32 * 4 * 4, 128))


# The pair swapped in a one-swap demo: 0 = slots {0, 1}, 1 = {0, 2}, 2 = {1, 2}.
pair_index = {(0, 1): 0, (0, 2): 1, (1, 2): 2}
pair = np.array([pair_index[tuple(sorted({a, b}))] if a != b else pair_index[tuple(sorted({0, 1, 2} - {a}))]
                 for a, b in zip(Y0, Y)])
labels = {"answer": Y, "start": Y0, "pair": pair}[args.target]
print(f"target {args.target}; chance (its most common slot on the test demos): "
      f"{np.bincount(labels[test]).max() / len(test):.3f}")


def fit(name, model, X):
    Yt = torch.from_numpy(labels)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-2)
    lossf = nn.CrossEntropyLoss()

    def accuracy(idx):
        model.eval()
        with torch.no_grad():
            pred = torch.cat([model(X[idx[k:k + 100]], L[idx[k:k + 100]]).argmax(1) for k in range(0, len(idx), 100)])
        model.train()
        return (pred.numpy() == labels[idx]), pred.numpy()

    best = (-1.0, None, 0, 0.0)
    for epoch in range(args.epochs):
        perm = np.random.permutation(train)
        for k in range(0, len(perm), 32):
            b = perm[k:k + 32]
            loss = lossf(model(X[b], L[b]), Yt[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
        v = accuracy(val)[0].mean()
        if v > best[0]:
            right, _ = accuracy(test)
            best = (v, right, epoch, accuracy(train)[0].mean())
    v, right, epoch, tr = best
    final_train = accuracy(train)[0].mean()
    by_swaps = " ".join(f"{s} swap{'s' if s > 1 else ''} {right[S[test] == s].mean():.2f}" for s in (1, 2, 3)
                        if (S[test] == s).any())
    print(f"{name:9s} test {right.mean():.3f} ({by_swaps}); val {v:.3f}, train {tr:.3f} at epoch {epoch + 1} "
          f"(train {final_train:.3f} after {args.epochs})", flush=True)


def fit_future(model, X):
    """Trains on the change K frames ahead (MSE, standardised), chosen by validation MSE; scores on the test demos
    how much of the target's variance it explains and whether its prediction's nearest answer centroid (the training
    demos' mean target per answer) is the answer. The same read on the true targets is the ceiling."""
    Ft = np.stack(F)
    fm, fs = Ft[train].mean(0), Ft[train].std(0) + 1e-6
    Ft = torch.from_numpy((Ft - fm) / fs)
    centroids = torch.stack([Ft[train][labels[train] == c].mean(0) for c in range(3)])

    def read(pred, idx):
        return (torch.cdist(pred, centroids).argmin(1).numpy() == labels[idx]).mean()

    def predict(idx):
        model.eval()
        with torch.no_grad():
            out = torch.cat([model(X[idx[k:k + 100]], L[idx[k:k + 100]]) for k in range(0, len(idx), 100)])
        model.train()
        return out

    def explained(pred, idx):
        return 1.0 - ((pred - Ft[idx]) ** 2).mean().item() / Ft[idx].var(0).mean().item()

    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-2)
    best = (-1e9, 0.0, 0.0, 0)
    for epoch in range(args.epochs):
        perm = np.random.permutation(train)
        for k in range(0, len(perm), 32):
            b = perm[k:k + 32]
            loss = ((model(X[b], L[b]) - Ft[b]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        v = explained(predict(val), val)
        if v > best[0]:
            pt = predict(test)
            best = (v, explained(pt, test), read(pt, test), epoch)
    v, r2, acc, epoch = best
    print(f"future+{args.ahead}: true targets' nearest answer centroid {read(Ft[test], test):.3f} (ceiling); "
          f"perceiver explains {r2:.3f} of the test variance (val {v:.3f}, epoch {epoch + 1}), its prediction's "
          f"nearest answer centroid {acc:.3f}", flush=True)


d = Xe.shape[2]
if args.ahead:
    fit_future(Perceiver(d, outputs=F[0].shape[0]), Xe)
for p in filter(None, args.probes.split(",")):
    if p == "last":
        fit("last", Last(d), Xe)
    elif p == "gru":
        fit("gru", Gru(d), Xe)
    elif p == "perceiver":
        fit("perceiver", Perceiver(d), Xe)
    elif p == "pixels":
        fit("pixels", Gru(0, frame=pixel_frame()), Xp)
    elif p == "first":
        fit("first", First(d), Xe)
    elif p == "first_pixels":
        fit("first_pix", First(3 * 32 * 32), Xp)
    else:
        raise SystemExit(f"unknown probe {p!r}: choose from first, first_pixels, last, gru, perceiver, pixels")
