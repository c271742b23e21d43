"""``generate_grid``: the occlusion paper's grid recordings (see :mod:`app.generate.scenes.grid`)."""

from app.generate.scenes.grid import GridConfig, generate_grid, variations

__all__ = ["GridConfig", "generate_grid", "variations"]
