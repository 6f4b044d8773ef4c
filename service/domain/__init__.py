"""The domain: the facade front ends call (core), the live controller and its journal (tuning), the plant
the service owns (plant), and what it computes on the plant's model (modeling, compute_pool)."""
from .core import ServiceCore
from .modeling import PreviewSpec
from .tuning import JournalEntry, Tuner

__all__ = ["JournalEntry", "PreviewSpec", "ServiceCore", "Tuner"]
