"""The paper reproduction (`nxt-balance reproduce`): an application of sim/, kept out of the numerics."""
from .report import reproduce

__all__ = ["reproduce"]
