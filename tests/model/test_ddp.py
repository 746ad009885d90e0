"""The DDP path: 2 CPU processes on gloo, 2 steps, both ranks end with identical (and changed) weights."""

import os
import socket

import torch
import torch.multiprocessing as mp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, entries, out: str) -> None:
    import torch.distributed as dist

    from unrio.model.training import load_train_config, train

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    cfg = load_train_config(1, "velocity", preset="tiny", epochs=1, batch=2, max_steps=2, val_fraction=0.0,
                            lr=1e-2)
    res = train(cfg, out, entries=entries, progress=False)
    torch.save({k: v.detach().clone() for k, v in res.model.state_dict().items()}, f"{out}/rank{rank}.pt")
    assert res.steps == 2
    dist.destroy_process_group()


def test_ddp_gloo_two_ranks_identical_weights(tmp_path, tiny_entries):
    from unrio.model.config import load_model_config
    from unrio.model.network import UnrioNet

    # fork: the children inherit the imported torch (spawn would re-import it: ~10 s per rank on 2 cores)
    mp.start_processes(_worker, args=(2, _free_port(), tiny_entries, str(tmp_path)), nprocs=2, join=True,
                       start_method="fork")
    a = torch.load(tmp_path / "rank0.pt")
    b = torch.load(tmp_path / "rank1.pt")
    torch.manual_seed(0)
    init = UnrioNet(load_model_config("tiny")).state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert any(not torch.equal(a[k], init[k]) for k in a if k.startswith("decoder"))
    assert (tmp_path / "model.safetensors").is_file()  # rank 0 wrote the checkpoint
