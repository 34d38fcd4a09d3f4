#!/usr/bin/python3
"""Converts OpenAI's CLIP weights (the .pt files clip.load downloads, e.g. ViT-B-32.pt) to safetensors.

The C++ loader (include/memoryvam/backbone/clip_weights.h) reads OpenAI's names as they are, so this only
changes the container: a TorchScript archive or a pickled state dict becomes a safetensors file, in the dtype
the file has (OpenAI ships float16; memoryvam computes in float32). The three integer entries OpenAI keeps next
to the weights (input_resolution, context_length, vocab_size) are dropped: the sizes come from the shapes.
Hugging Face CLIPModel files (model.safetensors) need no conversion.

  /usr/bin/python3 scripts/clip_convert.py ~/.cache/clip/ViT-B-32.pt ViT-B-32.safetensors
"""
import os
import sys

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "analysis"))
import safetensors_np  # noqa: E402

DROPPED = ("input_resolution", "context_length", "vocab_size")


def load_state_dict(path):
    try:
        return torch.jit.load(path, map_location="cpu").state_dict()  # what clip.load downloads
    except RuntimeError:
        return torch.load(path, map_location="cpu")  # a plain torch.save(state_dict)


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: clip_convert.py OPENAI_CLIP.pt OUT.safetensors")
    src, dst = sys.argv[1], sys.argv[2]
    sd = {k: v.detach().contiguous() for k, v in load_state_dict(src).items() if k not in DROPPED}
    if "visual.conv1.weight" not in sd and "token_embedding.weight" not in sd:
        sys.exit(f"{src}: no OpenAI CLIP keys (visual.conv1.weight, token_embedding.weight); is it a CLIP ViT file?")
    safetensors_np.save(dst, sd, {"format": "pt", "source": os.path.basename(src)})
    print(f"{dst}: {len(sd)} tensors")


if __name__ == "__main__":
    main()
