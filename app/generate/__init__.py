"""The scenario generator: synthetic handover recordings with exact ground truth (see README)."""
