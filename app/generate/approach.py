"""``generate_approach``: the tracking paper's approach recordings (see :mod:`app.generate.scenes.approach`)."""

from app.generate.scenes.approach import SCENARIOS, ApproachConfig, generate_approach

__all__ = ["SCENARIOS", "ApproachConfig", "generate_approach"]
