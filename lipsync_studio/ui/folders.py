"""Where the app keeps what it makes, shared by the controllers that read and write there."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class UserFolders:
    """Folders the app writes to; None for each is its place in the user data folder
    (``resources.user_data_dir``). Tests and the benchmarks point them at temporary folders.

    Attributes
    ----------
    data : the speakers and models File > New speaker makes (and Model… opens on)
    cache : the principal GMMs of L values trained in the app (``pipeline.retrain``)
    """

    data: Path | None = None
    cache: Path | None = None
