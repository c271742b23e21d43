"""Scenario families: the occlusion paper's grid and the tracking paper's approaches."""
