"""Shared test helpers (imported by the test modules; pytest puts tests/ on sys.path)."""

import json

import numpy as np

from hetpg import runs


def forget_settings(path, keys):
    """Rewrites run `path` as if written before settings `keys` existed: removes them from
    config.json and from the checkpoint's saved config (and the state only they have)."""
    config = json.loads((path / runs.CONFIG).read_text())
    (path / runs.CONFIG).write_text(json.dumps({k: v for k, v in config.items() if k not in keys}))
    with np.load(path / runs.CHECKPOINT, allow_pickle=False) as data:
        arrays = {key: data[key] for key in data.files}
    if "momentum" in keys:  # and the averaged direction it keeps
        arrays.pop("direction", None)
    meta = json.loads(str(arrays["meta"]))
    meta["config"] = {k: v for k, v in meta["config"].items() if k not in keys}
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path / runs.CHECKPOINT, **arrays)
