"""The shipped cases' SB3 DQN settings side by side, a column a case, each setting named once
(a case of one's own gives its TrainingRecipe any dqn_kwargs it likes): RL-Zoo's CartPole-v1
hyperparameters (the task learnt in ~20k steps), highway-env's published ones for
highway-fast, RL-Zoo's MountainCar-v0 ones (on the unmodified env). None: SB3's default."""

from __future__ import annotations

from typing import Any

CASES = ("cartpole", "highway", "mountaincar")
# fmt: off
SETTINGS: dict[str, tuple[float | int | None, ...]] = {
    #                          cartpole  highway  mountaincar
    "learning_rate":          (2.3e-3,   5e-4,    4e-3),
    "batch_size":             (64,       32,      128),
    "buffer_size":            (100_000,  15_000,  10_000),
    "learning_starts":        (1000,     200,     1000),
    "gamma":                  (0.99,     0.8,     0.98),
    "target_update_interval": (10,       50,      600),
    "train_freq":             (256,      1,       16),
    "gradient_steps":         (128,      1,       8),
    "exploration_fraction":   (0.16,     0.7,     0.2),
    "exploration_final_eps":  (0.04,     None,    0.07),
}
# fmt: on
NET_ARCH = (256, 256)  # every case's policy: two hidden layers of 256


def dqn_kwargs(case: str) -> dict[str, Any]:
    """`case`'s column, as the keyword arguments of SB3's DQN (a fresh dict each call)."""
    column = CASES.index(case)
    kwargs = {name: row[column] for name, row in SETTINGS.items() if row[column] is not None}
    return kwargs | {"policy_kwargs": dict(net_arch=list(NET_ARCH))}
