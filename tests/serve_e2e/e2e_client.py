#!/usr/bin/env python3
"""End-to-end checks of a running `memoryvam serve` through scripts/policy_client.py (run by serve_e2e_test.cpp).

usage: e2e_client.py PORT KEY_FILE PROMPT   — prints one line per check and "e2e ok" at the end; exits 1 on failure.
"""
import asyncio
import os
import sys
import urllib.request

import numpy as np
import websockets

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts"))
import msgpack_numpy  # noqa: E402
from policy_client import PolicyClient, PolicyServerError  # noqa: E402


def frame(step, h=64, w=64):
    img = np.full((h, w, 3), 40, np.uint8)
    x = (4 * step) % (w - 16)
    img[20:36, x:x + 16] = 220
    return img


def obs(step, prompt, **extra):
    return {"observation/image": frame(step), "observation/state": np.linspace(-0.5, 0.5, 8) + 0.01 * step,
            "observation/wrist_image": np.zeros((32, 32, 3), np.uint8), "prompt": prompt, **extra}


def check(cond, what):
    if not cond:
        print(f"FAILED: {what}")
        sys.exit(1)
    print(f"ok: {what}")


async def expect_refused(uri, key):
    try:
        await PolicyClient(uri, key).connect()
    except websockets.exceptions.InvalidStatusCode as e:
        return e.status_code
    return None


async def main(port, key, prompt):
    uri = f"ws://127.0.0.1:{port}"
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=10) as r:
        check(r.status == 200 and r.read() == b"OK\n", "GET /healthz answers 200 OK without a key")
    check(await expect_refused(uri, "wrong-key") == 401, "a wrong API key is refused with 401")
    check(await expect_refused(uri, None) == 401, "a missing API key is refused with 401")

    a = await PolicyClient(uri, key).connect()
    m = a.metadata
    check(m["needs_every_frame"] is True and m["action_horizon"] == 8 and m["action_dim"] == 7 and
          list(m["image_size"]) == [64, 64] and m["state_size"] == 8 and list(m["instructions"]) == [prompt] and
          1 <= m["replan_every"] <= 8, f"metadata {m}")
    r = await a.reset()
    check(r["reset"] is True and r["step"] == 0 and r["done"] is False, "reset starts an episode at step 0")
    r0 = await a.observe(obs(0, prompt))
    r1 = await a.observe(obs(1, prompt))
    check(r0["step"] == 1 and r1["step"] == 2 and "actions" not in r1 and r1["observed"] == 1,
          "observe-only frames are acknowledged without actions")
    r2 = await a.infer(obs(2, prompt))
    acts = r2["actions"]
    check(isinstance(acts, np.ndarray) and acts.dtype == np.float32 and acts.shape == (8, 7) and
          np.isfinite(acts).all(), "infer returns actions [8, 7] float32 as a numpy array (openpi's unpacker)")
    check(0.0 <= r2["completion"] <= 1.0 and isinstance(r2["done"], bool) and r2["step"] == 3 and
          r2["server_timing"]["infer_ms"] > 0, "infer carries completion, done, step and server_timing")

    # The same frames as one history stack on another connection give the same plan (each connection has its own
    # memory, and a stack is the same as observe-only frames).
    c = await PolicyClient(uri, key).connect()
    rc = await c.infer(obs(2, prompt, **{"observation/history_image": np.stack([frame(0), frame(1)])}))
    check(rc["observed"] == 3 and rc["step"] == 3 and np.array_equal(rc["actions"], acts),
          "a history_image stack equals the same frames sent observe-only")
    # reset replays the episode exactly.
    await a.reset()
    await a.observe(obs(0, prompt))
    await a.observe(obs(1, prompt))
    check(np.array_equal((await a.infer(obs(2, prompt)))["actions"], acts), "after reset the episode replays exactly")

    # A malformed frame closes that connection with 1011; the others keep working.
    b = await PolicyClient(uri, key).connect()
    try:
        await b.send_raw(b"\xc1")
        check(False, "malformed frame should fail")
    except PolicyServerError as e:
        check(e.close_code == 1011 and "not valid msgpack" in str(e) and "\n" not in str(e),
              f"a malformed frame gets a one-line error and close 1011 ({e})")
    b2 = await PolicyClient(uri, key).connect()
    bad = obs(0, prompt)
    bad["observation/image"] = bad["observation/image"].astype(np.float32)
    try:
        await b2.infer(bad)
        check(False, "float image should fail")
    except PolicyServerError as e:
        check(e.close_code == 1011 and "observation/image: dtype" in str(e), f"a wrong dtype is named ({e})")
    b3 = await PolicyClient(uri, key).connect()
    try:
        await b3.infer(obs(0, "an instruction nobody trained"))
        check(False, "unknown instruction should fail")
    except PolicyServerError as e:
        check(e.close_code == 1011 and "unknown instruction" in str(e), f"an unknown instruction is named ({e})")
    # Clients killed mid-request (TCP reset while their plan is computed) free their episode; nothing else notices.
    for _ in range(3):
        k = await websockets.connect(uri, extra_headers={"Authorization": f"Api-Key {key}"}, compression=None)
        await k.recv()
        await k.send(msgpack_numpy.packb({**obs(0, prompt), "infer": True}))
        k.transport.abort()
    await asyncio.sleep(0.5)
    r3 = await a.infer(obs(3, prompt))
    check(r3["step"] == 4 and r3["actions"].shape == (8, 7),
          "the other connection keeps working after the errors and the killed clients")
    d = await PolicyClient(uri, key).connect()
    check((await d.infer(obs(0, prompt)))["step"] == 1, "new connections are still accepted")
    for client in (a, c, d):
        await client.close()
    print("e2e ok")


if __name__ == "__main__":
    key = open(sys.argv[2]).read().strip()
    asyncio.run(main(int(sys.argv[1]), key, sys.argv[3]))
