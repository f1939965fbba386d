"""Reading waypoint files (.npz, .csv, MATLAB .mat)."""

__all__: list[str] = []
