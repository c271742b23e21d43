"""The scenario generator: synthetic handover recordings with exact ground truth (docs/generator.md)."""
