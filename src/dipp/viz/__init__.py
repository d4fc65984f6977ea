"""Figures and videos (matplotlib, imageio). Imported lazily by the CLI: nothing here runs on import."""
