"""One code path for N processes: 2 CPU processes (gloo) finish an epoch and end with identical weights."""

from __future__ import annotations

import os
import socket
import sys
from pathlib import Path

import torch
import torch.multiprocessing as mp

HERE = Path(__file__).resolve().parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, store_path: str, out: str, result_dir: str) -> None:
    sys.path.insert(0, str(HERE))
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(world), RANK=str(rank))
    torch.set_num_threads(1)
    from model_fixtures import ENCODER_INFO, tiny_config, word_features

    from kinetext.data.store import DatasetStore
    from kinetext.training.trainer import Trainer

    cfg = tiny_config(epochs=1)
    t = Trainer(cfg, DatasetStore.open(store_path), out, word_features(), ENCODER_INFO, progress=False)
    try:
        result = t.fit()
        weights = {k: v.contiguous() for k, v in t.model.state_dict().items()}
        from safetensors.torch import save_file

        save_file(weights, os.path.join(result_dir, f"rank{rank}.safetensors"), {"steps": str(result.steps)})
    finally:
        t.close()


def test_two_processes_finish_an_epoch_and_agree(tmp_path):
    from model_fixtures import synthetic_store
    from safetensors import safe_open

    store = synthetic_store(tmp_path / "store", n_train=16, n_val=4)
    mp.spawn(_worker, args=(2, _free_port(), str(store.path), str(tmp_path / "run"), str(tmp_path)), nprocs=2)
    tensors, steps = [], []
    for r in range(2):
        with safe_open(str(tmp_path / f"rank{r}.safetensors"), "pt") as f:
            tensors.append({k: f.get_tensor(k) for k in f.keys()})  # noqa: SIM118
            steps.append(int(f.metadata()["steps"]))
    assert steps == [2, 2]  # 16 items / (batch 4 x 2 processes) = 2 steps each
    assert tensors[0].keys() == tensors[1].keys()
    for k in tensors[0]:
        assert torch.equal(tensors[0][k], tensors[1][k]), k
    assert (tmp_path / "run" / "latest.safetensors").exists() and (tmp_path / "run" / "best.safetensors").exists()
