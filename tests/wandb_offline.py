"""Read a wandb offline run back from disk (its ``run-<id>.wandb`` transaction log), no network.

The log is LevelDB's record format (32 KiB blocks, records of a 7-byte header: CRC, length, type
full / first / middle / last) after a 7-byte ``:W&B`` header; each record is a ``wandb.Record``
protobuf.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

BLOCK = 32768


def records(path: Path):
    from wandb.proto import wandb_internal_pb2 as pb

    data = Path(path).read_bytes()
    assert data[:4] == b":W&B", f"{path} is not a wandb transaction log"
    pos, chunks = 7, b""
    while pos + 7 <= len(data):
        left = BLOCK - pos % BLOCK
        if left < 7:  # a block's tail too short for a header is padding
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        if length == 0 and kind == 0:
            pos += left
            continue
        chunk = data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        chunks = chunk if kind in (1, 2) else chunks + chunk
        if kind in (1, 4):
            record = pb.Record()
            record.ParseFromString(chunks)
            yield record


def read_run(run_dir: Path) -> dict:
    """``offline-run-*`` folder -> its id, name, group, job type, tags, exit code (``None``: not
    finished), summary (the last value of each key), history keys and image files."""
    (log,) = Path(run_dir).glob("run-*.wandb")
    out = {"exit_code": None, "summary": {}, "history_keys": set()}
    for r in records(log):
        kind = r.WhichOneof("record_type")
        if kind == "run":
            run = r.run
            out.update(id=run.run_id, name=run.display_name, group=run.run_group, job_type=run.job_type)
            out["tags"] = list(run.tags)
        elif kind == "summary":
            for item in r.summary.update:
                key = item.key or "/".join(item.nested_key)
                out["summary"][key] = json.loads(item.value_json)
        elif kind == "history":
            for item in r.history.item:
                key = item.key or "/".join(item.nested_key)
                out["history_keys"].add(key)
        elif kind == "exit":
            out["exit_code"] = r.exit.exit_code
    out["images"] = sorted(Path(run_dir).glob("files/media/images/**/*.png"))
    out["tables"] = sorted(Path(run_dir).glob("files/media/table/**/*.table.json"))
    return out
