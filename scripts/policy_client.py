#!/usr/bin/env python3
"""Client for `memoryvam serve` (docs/server.md): asyncio websockets 10.x + msgpack, Debian's /usr/bin/python3.

    import asyncio, numpy as np, policy_client
    async def main():
        async with policy_client.PolicyClient("ws://127.0.0.1:8000", api_key=None) as client:
            meta = client.metadata                      # action_horizon, replan_every, image_size, state_size, ...
            await client.reset()
            obs = {"observation/image": np.zeros((64, 64, 3), np.uint8),
                   "observation/state": np.zeros(8, np.float32), "prompt": meta["instructions"][0]}
            reply = await client.infer(obs)             # reply["actions"] [H_a, 7] float32
            await client.observe(obs)                   # between replans: the memory still sees the frame
    asyncio.run(main())

The wire format is openpi's (msgpack_numpy.py beside this file), so openpi's own clients work for the plain
infer path; a memory policy also needs every frame (observe() or an observation/history_image stack).
Errors from the server (a text frame, then close 1011) raise PolicyServerError with the server's message.

Command line: `policy_client.py --uri ws://127.0.0.1:8000 [--api-key-file F] metadata` prints the metadata;
`... smoke` sends one observe frame and one infer frame made of zeros and prints the reply.
"""
import argparse
import asyncio
import os
import sys

import numpy as np
import websockets

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import msgpack_numpy  # noqa: E402


class PolicyServerError(RuntimeError):
    """The server answered with an error text frame (and closes the connection with code 1011)."""

    def __init__(self, message, close_code=None):
        super().__init__(message)
        self.close_code = close_code


class PolicyClient:
    """One connection = one episode stream on the server (its own memory)."""

    def __init__(self, uri="ws://127.0.0.1:8000", api_key=None, open_timeout=30):
        self.uri = uri
        self.api_key = api_key
        self.open_timeout = open_timeout
        self.metadata = None
        self._ws = None

    async def connect(self):
        headers = {"Authorization": f"Api-Key {self.api_key}"} if self.api_key else None
        # compression=None and max_size=None as openpi's client: frames are big, incompressible arrays.
        self._ws = await websockets.connect(self.uri, extra_headers=headers, compression=None, max_size=None,
                                            open_timeout=self.open_timeout)
        self.metadata = msgpack_numpy.unpackb(await self._recv())
        return self

    async def __aenter__(self):
        return await self.connect()

    async def __aexit__(self, *exc):
        await self.close()

    async def close(self):
        if self._ws is not None:
            await self._ws.close()

    async def _recv(self):
        frame = await self._ws.recv()
        if isinstance(frame, str):
            # The server closes with 1011 right after its error text.
            try:
                await asyncio.wait_for(self._ws.wait_closed(), 5)
            except asyncio.TimeoutError:
                pass
            raise PolicyServerError(frame, self._ws.close_code)
        return frame

    async def send_raw(self, data):
        """Sends bytes as one binary frame and returns the unpacked reply (fault tests)."""
        await self._ws.send(data)
        return msgpack_numpy.unpackb(await self._recv())

    async def infer(self, obs):
        """obs: {"observation/image": [H, W, 3] uint8, "observation/state": [D] float, "prompt": str, optional
        "observation/history_image": [n, H, W, 3] uint8 (frames since the last call, oldest first)}."""
        return await self.send_raw(msgpack_numpy.packb({**obs, "infer": True}))

    async def observe(self, obs):
        """The frame goes into the episode's memory; no plan ("infer": false)."""
        return await self.send_raw(msgpack_numpy.packb({**obs, "infer": False}))

    async def reset(self):
        """Starts a new episode on this connection."""
        return await self.send_raw(msgpack_numpy.packb({"reset": True}))


def zeros_observation(meta):
    h, w = meta["image_size"]
    return {
        "observation/image": np.zeros((h, w, 3), np.uint8),
        "observation/state": np.zeros(meta["state_size"], np.float32),
        "prompt": meta["instructions"][0] if meta["instructions"] else "do the task",
    }


async def _main(args):
    key = open(args.api_key_file).read().strip() if args.api_key_file else None
    async with PolicyClient(args.uri, key) as client:
        print({k: v for k, v in client.metadata.items()})
        if args.command == "smoke":
            obs = zeros_observation(client.metadata)
            print(await client.observe(obs))
            reply = await client.infer(obs)
            print({k: (v.shape if isinstance(v, np.ndarray) else v) for k, v in reply.items()})


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--uri", default="ws://127.0.0.1:8000")
    parser.add_argument("--api-key-file")
    parser.add_argument("command", choices=["metadata", "smoke"])
    asyncio.run(_main(parser.parse_args()))
