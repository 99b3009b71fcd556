"""Scaling: training step time vs sequence length and batch size, generation time vs motion length, and the
throughput of 2-process distributed (gloo, DistributedDataParallel) CPU training against 1 process.

Short by design (1 warm-up + `--steps` timed steps per point, random inputs of the given shape: cached text
features are arrays, so this is what a step costs). The training step is the trainer's: forward, D + G
backward, clipping, Adam. Generation is the model alone (random word features, no text encoder).

    python benchmarks/bench_scaling.py --preset cpu --threads 1
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import load_now, machine, peak_rss_mib, set_threads, summarise, write_result  # noqa: E402

WORDS = 12


def build(preset: str, k: int, seed: int = 0):
    import torch

    from kinetext.config import make_config
    from kinetext.models.registry import build_model

    cfg = make_config(preset, None)
    cfg.model.text_dim = k
    torch.manual_seed(seed)
    return build_model(cfg), cfg


def train_step_fn(model, cfg, batch: int, frames: int, k: int, ddp=None):
    import torch

    from kinetext.data.batches import Batch
    from kinetext.training.trainer import make_optimizer, train_step

    opt = make_optimizer(model, cfg.optim)
    data = Batch(
        torch.randn(batch, frames, 64),
        torch.full((batch,), frames),
        torch.randn(batch, WORDS, k),
        torch.full((batch,), WORDS, dtype=torch.long),
    )
    run = ddp if ddp is not None else model

    def step() -> None:
        train_step(run, opt, data, cfg.optim.grad_clip)

    return step


def time_steps(step, steps: int) -> dict:
    step()  # warm-up
    times = []
    for _ in range(steps):
        t = time.perf_counter()
        step()
        times.append(time.perf_counter() - t)
    return summarise(times) | {"load_1m": load_now()}


def _ddp_worker(
    rank: int, world: int, port: int, preset: str, k: int, batch: int, frames: int, steps: int, flush: bool, q
):
    import torch
    import torch.distributed as dist
    from torch.nn.parallel import DistributedDataParallel

    torch.set_num_threads(1)
    torch.set_flush_denormal(flush)
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        model, cfg = build(preset, k)
        ddp = DistributedDataParallel(model, find_unused_parameters=False)
        step = train_step_fn(model, cfg, batch, frames, k, ddp=ddp)
        dist.barrier()
        r = time_steps(step, steps)
        if rank == 0:
            q.put(r)
    finally:
        dist.destroy_process_group()


def distributed(preset: str, k: int, batch: int, frames: int, steps: int, flush: bool, world: int = 2) -> dict:
    import socket

    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ctx = mp.get_context("spawn")
    q = ctx.SimpleQueue()
    mp.start_processes(
        _ddp_worker, args=(world, port, preset, k, batch, frames, steps, flush, q), nprocs=world, start_method="spawn"
    )
    return q.get()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--steps", type=int, default=2)
    p.add_argument("--lengths", default="32,64,128,256")
    p.add_argument("--batches", default="8,16,32,64")
    p.add_argument("--gen-lengths", default="25,50,125,250,500")
    p.add_argument("--text-dim", type=int, default=1536, help="K (1,536 = the default minilm encoder)")
    p.add_argument("--skip", default="", help="comma list of parts to skip: length,batch,generate,distributed")
    p.add_argument(
        "--flush-denormal", action="store_true", help="torch.set_flush_denormal(True): subnormal floats become 0"
    )
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    set_threads(args.threads)
    import torch

    flush = bool(args.flush_denormal and torch.set_flush_denormal(True))

    skip = set(filter(None, args.skip.split(",")))
    k = args.text_dim
    res: dict = {"benchmark": "scaling", "preset": args.preset, "text_dim": k, "words": WORDS, "flush_denormal": flush}
    model, cfg = build(args.preset, k)
    if "length" not in skip:
        rows = []
        for t in map(int, args.lengths.split(",")):
            r = time_steps(train_step_fn(model, cfg, 32, t, k), args.steps)
            rows.append({"batch": 32, "frames": t} | r | {"samples_per_s": 32 / r["median_s"]})
        res["train_vs_length"] = rows
    if "batch" not in skip:
        rows = []
        for b in map(int, args.batches.split(",")):
            r = time_steps(train_step_fn(model, cfg, b, 32, k), args.steps)
            rows.append({"batch": b, "frames": 32} | r | {"samples_per_s": b / r["median_s"]})
        res["train_vs_batch"] = rows
    if "generate" not in skip:
        model.eval()
        rows = []
        for b in (1, 32):
            words, lengths = torch.randn(b, WORDS, k), torch.full((b,), WORDS)
            for n in map(int, args.gen_lengths.split(",")):
                r = time_steps(lambda b=b, n=n, w=words, ln=lengths: model.generate(w, ln, n), max(3, args.steps))
                rows.append({"batch": b, "frames": n} | r | {"ms_per_frame": 1000 * r["median_s"] / n})
        res["generate_vs_length"] = rows
    if "distributed" not in skip:
        one = time_steps(train_step_fn(*build(args.preset, k), 32, 32, k), args.steps)
        two = distributed(args.preset, k, 32, 32, args.steps, flush)
        res["distributed"] = {
            "batch_per_process": 32,
            "frames": 32,
            "threads_per_process": 1,
            "one_process": one | {"samples_per_s": 32 / one["median_s"]},
            "two_processes_gloo": two | {"samples_per_s": 64 / two["median_s"]},
        }
    res["peak_rss_mib"] = peak_rss_mib()
    res["machine"] = machine()
    write_result("scaling", res, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
