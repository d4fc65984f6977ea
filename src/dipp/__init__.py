"""DIPP: a diffusion-based potential planner for Object-Goal Navigation that maps while it navigates."""

__version__ = "0.1.0"
