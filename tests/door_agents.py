"""Agent functions for the doors' fault tests (tests/test_reliability_doors.py): one that
answers well, and the ways a user's function can answer badly."""

import numpy as np


def q(obs):
    """Two Q-values from the first state number: deterministic, finite."""
    return np.array([obs[0], -obs[0]])


def raises(obs):
    raise RuntimeError("the agent's own bug")


def text(obs):
    return "two"


def ragged(obs):
    return [[1.0], [2.0, 3.0]]


def too_many(obs):
    return np.zeros(3)


def nan(obs):
    return np.array([np.nan, 0.0])


def inf(obs):
    return np.array([np.inf, 0.0])


def nothing(obs):
    return None


def objects(obs):
    return np.array([object(), object()])


def complex_numbers(obs):
    return np.array([1j, 2j])
