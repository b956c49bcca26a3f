#!/usr/bin/env python3
"""A TCP proxy between the two sites' zenoh endpoints, for the two-site tests: it delays
every chunk of bytes by DELAY +- JITTER ms (uniform, seeded) in each direction without
reordering (a chunk never overtakes the one before it, as on one TCP stream), and cuts
the link on SIGUSR1: every connection is closed and new ones are refused for
--cut-seconds, as when a network goes away. This machine's kernel has no netem; this is
its stand-in. Standard library only.

Prints one line per event on stdout, with time.monotonic() (CLOCK_MONOTONIC, the clock of
the samples' stamps): "listening", "connected", "cut", "restored", "closed".
"""
import argparse
import asyncio
import random
import signal
import sys
import time


def log(*words):
    print(f"{time.monotonic():.6f}", *words, flush=True)


class Proxy:
    def __init__(self, args):
        self.args = args
        self.rng = random.Random(args.seed)
        self.cut_until = 0.0
        self.connections = set()
        self.bytes = {"a->b": 0, "b->a": 0}

    def delay(self):
        d = self.args.delay_ms + self.rng.uniform(-self.args.jitter_ms, self.args.jitter_ms)
        return max(d, 0.0) / 1000.0

    async def pipe(self, reader, writer, way):
        """Copies reader to writer, each chunk delivered at its own time, in order."""
        queue = asyncio.Queue()

        async def deliver():
            while True:
                at, data = await queue.get()
                if data is None:
                    break
                wait = at - time.monotonic()
                if wait > 0:
                    await asyncio.sleep(wait)
                writer.write(data)
                await writer.drain()
                self.bytes[way] += len(data)

        task = asyncio.create_task(deliver())
        last = 0.0
        try:
            while True:
                data = await reader.read(65536)
                if not data:
                    break
                last = max(time.monotonic() + self.delay(), last)
                queue.put_nowait((last, data))
        except (ConnectionError, asyncio.CancelledError):
            pass
        queue.put_nowait((0.0, None))
        try:
            await task
        except (ConnectionError, asyncio.CancelledError):
            pass

    async def handle(self, a_reader, a_writer):
        if time.monotonic() < self.cut_until:
            a_writer.close()
            return
        try:
            b_reader, b_writer = await asyncio.open_connection(self.args.target_host, self.args.target)
        except OSError:
            a_writer.close()
            return
        log("connected", a_writer.get_extra_info("peername")[1])
        tasks = (
            asyncio.create_task(self.pipe(a_reader, b_writer, "a->b")),
            asyncio.create_task(self.pipe(b_reader, a_writer, "b->a")),
        )
        conn = (a_writer, b_writer, tasks)
        self.connections.add(conn)
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        self.drop(conn)
        log("closed")

    def drop(self, conn):
        a_writer, b_writer, tasks = conn
        for t in tasks:
            t.cancel()
        for w in (a_writer, b_writer):
            w.close()
        self.connections.discard(conn)

    def cut(self):
        self.cut_until = time.monotonic() + self.args.cut_seconds
        log("cut", f"{self.args.cut_seconds}")
        for conn in list(self.connections):
            self.drop(conn)
        asyncio.get_running_loop().call_later(self.args.cut_seconds, lambda: log("restored"))

    async def run(self):
        server = await asyncio.start_server(self.handle, self.args.listen_host, self.args.listen)
        loop = asyncio.get_running_loop()
        loop.add_signal_handler(signal.SIGUSR1, self.cut)
        stop = asyncio.Event()
        loop.add_signal_handler(signal.SIGTERM, stop.set)
        loop.add_signal_handler(signal.SIGINT, stop.set)
        log("listening", self.args.listen, "->", self.args.target,
            f"delay {self.args.delay_ms} +- {self.args.jitter_ms} ms")
        async with server:
            await stop.wait()
        log("bytes", self.bytes["a->b"], self.bytes["b->a"])


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--listen", type=int, required=True, help="port to accept on")
    p.add_argument("--target", type=int, required=True, help="port to connect to")
    p.add_argument("--listen-host", default="127.0.0.1",
                   help="address to accept on (default 127.0.0.1; the two-site test gives "
                        "its network namespace's own)")
    p.add_argument("--target-host", default="127.0.0.1", help="address to connect to")
    p.add_argument("--delay-ms", type=float, default=20.0)
    p.add_argument("--jitter-ms", type=float, default=5.0)
    p.add_argument("--cut-seconds", type=float, default=2.0)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    if not (0 <= args.jitter_ms <= args.delay_ms):
        sys.exit("proxy: need 0 <= --jitter-ms <= --delay-ms")
    asyncio.run(Proxy(args).run())


if __name__ == "__main__":
    main()
