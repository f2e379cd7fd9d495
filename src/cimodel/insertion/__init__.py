"""Insertion of the electrode array: the lumen it is pushed into and the rod simulation."""

from .lumen import SweptLumen
from .rod import InsertionConfig, InsertionResult, RodModel, simulate_insertion

__all__ = ["SweptLumen", "RodModel", "InsertionConfig", "InsertionResult", "simulate_insertion"]
