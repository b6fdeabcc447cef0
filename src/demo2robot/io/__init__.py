"""File formats: TUM and CSV trajectories, segment labels (see ``DESIGN.md``, "Files")."""

from demo2robot.io.tum import (
    read_corrected,
    read_segments_csv,
    read_trajectory,
    write_segments_csv,
    write_tum,
)

__all__ = [
    "read_corrected",
    "read_segments_csv",
    "read_trajectory",
    "write_segments_csv",
    "write_tum",
]
