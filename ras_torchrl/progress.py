"""Progress bars (tqdm) by one setting, the ``progress_bar`` key: ``auto``, ``true`` or ``false``.

``auto`` (the default) shows the bars on a terminal and turns them off when the output is a file
or a pipe (SLURM, Docker and CI logs), or when ``TQDM_DISABLE`` is set; the logs keep a line per
evaluation instead.
"""

from __future__ import annotations

import os

from tqdm.auto import tqdm

SETTINGS = ("auto", True, False)


def check(setting) -> None:
    if setting not in SETTINGS or (setting != "auto" and not isinstance(setting, bool)):
        raise ValueError(f"progress_bar must be auto, true or false, got {setting!r}")


def disabled(setting) -> bool | None:
    """tqdm's ``disable=`` for ``setting`` (``None``: off when the output is not a terminal)."""
    if setting is None or setting == "auto":
        return True if os.environ.get("TQDM_DISABLE", "").lower() in ("1", "true", "yes") else None
    return not setting


def bar(setting, **kwargs) -> tqdm:
    """A tqdm bar shown as ``setting`` says."""
    return tqdm(disable=disabled(setting), dynamic_ncols=True, **kwargs)
