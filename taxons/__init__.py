"""taxons: Task Agnostic eXploration of Outcome spaces through Novelty and Surprise.

A repertoire of diverse controllers built from what a camera sees (Paolo et al., ICRA 2020).
"""

__version__ = "0.1.0"
