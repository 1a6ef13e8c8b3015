"""The bundled real recorded trajectories (BSD, from the ROS ``articulation`` stack) and their labels."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

# folder -> joint type shown by the mechanism (from the data set's README); None = unlabelled
LABELS: dict[str, str | None] = {
    "mechanisms_iros_2010/left_door": "revolute",
    "mechanisms_iros_2010/right_door": "revolute",
    "mechanisms_iros_2010/dishwasher": "revolute",
    "mechanisms_iros_2010/drawer": "prismatic",
    "cabinet_one": "revolute",
    "drawer_one": "prismatic",
    "microwave": "revolute",
    "kitchen": None,
}


@dataclass(frozen=True)
class RealLog:
    path: Path
    folder: str
    label: str | None

    @property
    def name(self) -> str:
        return f"{self.folder}/{self.path.name}"


def data_root() -> Path:
    return Path(str(resources.files("kinograph") / "data" / "real-tracks"))


def real_logs(labelled_only: bool = False) -> list[RealLog]:
    root = data_root()
    out = []
    for folder, label in LABELS.items():
        if labelled_only and label is None:
            continue
        for p in sorted((root / folder).glob("*.log")):
            out.append(RealLog(p, folder, label))
    return out
