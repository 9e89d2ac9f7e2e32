"""Controllers: what the plant's inputs are commanded to, from measurements and estimates."""

from mjfault.control.open_loop import OpenLoop, make_controller

__all__ = ["OpenLoop", "make_controller"]
