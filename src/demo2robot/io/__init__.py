"""File formats: TUM and CSV trajectories (see ``DESIGN.md``, "Files")."""

from demo2robot.io.tum import read_trajectory, write_segments_csv, write_tum

__all__ = ["read_trajectory", "write_segments_csv", "write_tum"]
