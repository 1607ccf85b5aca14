"""Drift between two calibrations, compared on what they command (legs over the workspace), with the
gauge removed across frame conventions; ``changed`` = significant and above the practical threshold."""
