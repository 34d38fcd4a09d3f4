#!/usr/bin/python3
"""Golden reference for the CLIP encoders and tokenizer (include/memoryvam/backbone/clip_*.h).

The reference is OpenAI's published CLIP code (github.com/openai/CLIP: clip/model.py, clip/simple_tokenizer.py),
run from a checkout the user points at; none of it is copied into this tree. The script

1. learns a toy byte-level BPE (60 merges) on membench-like instructions and writes it in both forms users have:
   OpenAI's gzipped merges file and Hugging Face's vocab.json + merges.txt;
2. tokenizes test strings with OpenAI's SimpleTokenizer + clip.tokenize's rules (start/end tokens, truncation);
3. builds a tiny random CLIP with model.py's classes (ViT: image 32, patch 8, width 32, 2 layers, 4 heads;
   text: context 16, width 32, 2 layers, 4 heads; embed 16), randomises every LayerNorm and bias so a swapped
   mapping shows, saves its state dict with torch.save, and converts it with scripts/clip_convert.py to the
   OpenAI-named safetensors file; renames it to Hugging Face CLIPModel names for the second file;
4. preprocesses uint8 images with PIL exactly as clip.load's transform does (Resize(bicubic) of the shortest side,
   CenterCrop, /255, Normalize) and writes pixels, image embeddings, token sequences and pooled text vectors.

Run with Debian's interpreter (needs python3-torch, python3-numpy, python3-regex, python3-pil):
  git clone https://github.com/openai/CLIP /tmp/CLIP   # or any checkout
  /usr/bin/python3 scripts/golden/clip_golden.py --clip-repo /tmp/CLIP
ftfy (not in Debian) is replaced by the identity: it only repairs mis-decoded text, and the test strings are clean.
"""
import argparse
import gzip
import importlib.util
import json
import os
import subprocess
import sys
import types
from collections import Counter

import numpy as np
import torch
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "analysis"))
import safetensors_np  # noqa: E402

CORPUS = [
    "pick up the bowl and place it back on the plate",
    "pick up the bottle and place it back on the plate",
    "put the bowl on the plate three times",
    "move the toy onto the plate, then put it back where it started",
    "lift the cup the toy was hidden under",
    "swap the 2 bowls on their plates using the empty plate",
    "rotate the 3 bowls on their plates from left to right using the empty plate",
]
# Test strings: membench instructions, case and whitespace, contractions, digits, punctuation runs, special
# tokens in text, HTML entities, non-ASCII letters, an empty string, and one longer than the context (truncation).
TEXTS = CORPUS[:3] + [
    "  Pick UP\tthe   BOWL\n",
    "it's the toy's plate; don't they'll we'd i'm you've",
    "place 3 bowls, 12 times!!! (left-to-right) ...",
    "a <|endoftext|> b <|startoftext|>c",
    "bowl &amp; plate &lt;3",
    "café déjà vu",
    "",
    "the bowl the plate the bowl the plate the bowl the plate the bowl the plate",
]
CONTEXT = 16
NUM_MERGES = 60


def load_module(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def learn_merges(tok_mod, corpus, n):
    """Greedy byte-level BPE on the corpus words (ties broken by the pair's text, so the file is deterministic)."""
    enc = tok_mod.bytes_to_unicode()
    words = Counter()
    for line in corpus:
        for w in line.lower().split():
            w = "".join(c for c in w if c.isalnum())
            if w:
                chars = [enc[b] for b in w.encode("utf-8")]
                words[tuple(chars[:-1]) + (chars[-1] + "</w>",)] += 1
    merges = []
    for _ in range(n):
        pairs = Counter()
        for w, c in words.items():
            for a, b in zip(w, w[1:]):
                pairs[(a, b)] += c
        if not pairs:
            break
        best = min(pairs, key=lambda p: (-pairs[p], p))
        merges.append(best)
        new_words = Counter()
        for w, c in words.items():
            out, i = [], 0
            while i < len(w):
                if i + 1 < len(w) and (w[i], w[i + 1]) == best:
                    out.append(w[i] + w[i + 1])
                    i += 2
                else:
                    out.append(w[i])
                    i += 1
            new_words[tuple(out)] += c
        words = new_words
    return merges


def tokenize(tokenizer, text, context):
    """clip.tokenize(texts, context_length, truncate=True) for one string, zero-padded."""
    sot, eot = tokenizer.encoder["<|startoftext|>"], tokenizer.encoder["<|endoftext|>"]
    ids = [sot] + tokenizer.encode(text) + [eot]
    if len(ids) > context:
        ids = ids[:context]
        ids[-1] = eot
    return ids + [0] * (context - len(ids))


def randomise_norms_and_biases(model, gen):
    for name, p in model.named_parameters():
        if name.endswith(".bias") or "ln_" in name:
            with torch.no_grad():
                p.add_(0.1 * torch.randn(p.shape, generator=gen))


def openai_to_hf(sd):
    """OpenAI CLIP state-dict names → Hugging Face CLIPModel names (the table in docs/backbone.md)."""
    hf = {}

    def blocks(src, dst):
        layers = sorted({int(k.split(".")[len(src.split("."))]) for k in sd if k.startswith(src + ".")})
        for i in layers:
            s, d = f"{src}.{i}.", f"{dst}.{i}."
            w, b = sd[s + "attn.in_proj_weight"].chunk(3, 0), sd[s + "attn.in_proj_bias"].chunk(3, 0)
            for j, qkv in enumerate("qkv"):
                hf[d + f"self_attn.{qkv}_proj.weight"] = w[j]
                hf[d + f"self_attn.{qkv}_proj.bias"] = b[j]
            for a, c in [("attn.out_proj", "self_attn.out_proj"), ("ln_1", "layer_norm1"), ("ln_2", "layer_norm2"),
                         ("mlp.c_fc", "mlp.fc1"), ("mlp.c_proj", "mlp.fc2")]:
                hf[d + c + ".weight"] = sd[s + a + ".weight"]
                hf[d + c + ".bias"] = sd[s + a + ".bias"]

    v, t = "vision_model.", "text_model."
    hf[v + "embeddings.class_embedding"] = sd["visual.class_embedding"]
    hf[v + "embeddings.patch_embedding.weight"] = sd["visual.conv1.weight"]
    hf[v + "embeddings.position_embedding.weight"] = sd["visual.positional_embedding"]
    n_pos = sd["visual.positional_embedding"].shape[0]
    hf[v + "embeddings.position_ids"] = torch.arange(n_pos).unsqueeze(0)  # a buffer older HF files carry
    for a, c in [("ln_pre", "pre_layrnorm"), ("ln_post", "post_layernorm")]:
        hf[v + c + ".weight"], hf[v + c + ".bias"] = sd[f"visual.{a}.weight"], sd[f"visual.{a}.bias"]
    blocks("visual.transformer.resblocks", v + "encoder.layers")
    hf["visual_projection.weight"] = sd["visual.proj"].t()
    hf[t + "embeddings.token_embedding.weight"] = sd["token_embedding.weight"]
    hf[t + "embeddings.position_embedding.weight"] = sd["positional_embedding"]
    hf[t + "embeddings.position_ids"] = torch.arange(sd["positional_embedding"].shape[0]).unsqueeze(0)
    blocks("transformer.resblocks", t + "encoder.layers")
    hf[t + "final_layer_norm.weight"], hf[t + "final_layer_norm.bias"] = sd["ln_final.weight"], sd["ln_final.bias"]
    hf["text_projection.weight"] = sd["text_projection"].t()
    hf["logit_scale"] = sd["logit_scale"]
    return hf


def pil_preprocess(img_u8, size, mean, std):
    """clip.load's transform on a PIL image: Resize(size, BICUBIC), CenterCrop(size), ToTensor, Normalize."""
    im = Image.fromarray(img_u8)
    w, h = im.size
    if w <= h:
        nw, nh = size, int(size * h / w)
    else:
        nw, nh = int(size * w / h), size
    im = im.resize((nw, nh), Image.BICUBIC)
    top, left = int(round((nh - size) / 2.0)), int(round((nw - size) / 2.0))
    im = im.crop((left, top, left + size, top + size))
    x = torch.from_numpy(np.asarray(im).copy()).permute(2, 0, 1).float() / 255.0
    return (x - torch.tensor(mean).view(3, 1, 1)) / torch.tensor(std).view(3, 1, 1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--clip-repo", required=True, help="a checkout of github.com/openai/CLIP")
    ap.add_argument("--out", default=os.path.join(HERE, "..", "..", "tests", "data", "golden", "clip"))
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    sys.modules["ftfy"] = types.SimpleNamespace(fix_text=lambda s: s)
    tok_mod = load_module(os.path.join(args.clip_repo, "clip", "simple_tokenizer.py"), "simple_tokenizer")
    model_mod = load_module(os.path.join(args.clip_repo, "clip", "model.py"), "clip_model")

    # 1. Toy BPE in both file forms.
    merges = learn_merges(tok_mod, CORPUS, NUM_MERGES)
    body = "\n".join(f"{a} {b}" for a, b in merges)
    with gzip.GzipFile(os.path.join(args.out, "bpe_tiny.txt.gz"), "wb", mtime=0) as f:
        f.write(("\"bpe_tiny.txt#version: 0.2\n" + body).encode("utf-8"))
    tokenizer = tok_mod.SimpleTokenizer(os.path.join(args.out, "bpe_tiny.txt.gz"))
    with open(os.path.join(args.out, "vocab.json"), "w", encoding="utf-8") as f:
        json.dump(tokenizer.encoder, f, ensure_ascii=False)
    with open(os.path.join(args.out, "merges.txt"), "w", encoding="utf-8") as f:
        f.write("#version: 0.2\n" + body + "\n")

    # 2. Token ids by the reference tokenizer.
    ids = [tokenize(tokenizer, s, CONTEXT) for s in TEXTS]
    with open(os.path.join(args.out, "tokens.json"), "w", encoding="utf-8") as f:
        json.dump({"context_length": CONTEXT, "texts": TEXTS, "ids": ids,
                   "bpe": [tokenizer.encode(s) for s in TEXTS]}, f, ensure_ascii=False, indent=1)

    # 3. A tiny random CLIP from model.py's classes (4 heads: model.py's own rule width // 64 would give 0).
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    model = model_mod.CLIP(embed_dim=16, image_resolution=32, vision_layers=2, vision_width=64, vision_patch_size=8,
                           context_length=CONTEXT, vocab_size=len(tokenizer.encoder), transformer_width=32,
                           transformer_heads=4, transformer_layers=2)
    model.visual = model_mod.VisionTransformer(input_resolution=32, patch_size=8, width=32, layers=2, heads=4,
                                               output_dim=16)
    model.initialize_parameters()
    randomise_norms_and_biases(model, gen)
    model.eval()
    pt = os.path.join(args.out, "tiny_openai.pt")
    torch.save(model.state_dict(), pt)
    subprocess.run([sys.executable, os.path.join(HERE, "..", "clip_convert.py"), pt,
                    os.path.join(args.out, "tiny_openai.safetensors")], check=True)
    os.remove(pt)
    hf = openai_to_hf({k: v.detach() for k, v in model.state_dict().items()})
    safetensors_np.save(os.path.join(args.out, "tiny_hf.safetensors"), hf, {"format": "pt"})

    # 4. Images of three shapes (downscale with crop, same size, upscale) through PIL and the model.
    mean, std = (0.48145466, 0.4578275, 0.40821073), (0.26862954, 0.26130258, 0.27577711)
    rng = np.random.default_rng(7)
    out = {}
    pixels = []
    for i, (h, w) in enumerate([(40, 52), (32, 32), (20, 27)]):
        img = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
        out[f"image{i}"] = torch.from_numpy(img)
        pixels.append(pil_preprocess(img, 32, mean, std))
    out["pixels"] = torch.stack(pixels)
    text = torch.tensor(ids)
    with torch.no_grad():
        out["image_embeds"] = model.encode_image(out["pixels"])
        x = model.token_embedding(text) + model.positional_embedding
        x = model.ln_final(model.transformer(x.permute(1, 0, 2)).permute(1, 0, 2))
        out["text_tokens"] = x
        out["text_pooled"] = model.encode_text(text)
    out["text_ids"] = text
    safetensors_np.save(os.path.join(args.out, "clip_golden.safetensors"), out,
                        {"source": "scripts/golden/clip_golden.py", "reference": "openai/CLIP model.py"})
    print("wrote", args.out)


if __name__ == "__main__":
    main()
