"""Datasets: D4RL HDF5 and Minari readers, IQL preprocessing, the id registry. (Making the generated
datasets is the behaviour stage's job: :mod:`qdot.behaviour.make`.)"""

from qdot.data.loader import Dataset, load_dataset
from qdot.data.transitions import Preprocessing, Transitions
from qdot.errors import DataError

__all__ = ["DataError", "Dataset", "Preprocessing", "Transitions", "load_dataset"]
