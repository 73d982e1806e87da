"""The action of a latent step: one rule for the training windows and the probes.

Kept free of the simulator's imports: the planner's side (``pdejepa.plan``) uses it too.
"""

from __future__ import annotations


def latent_step_actions(native_actions, stride: int):
    """The action of each latent step from native per-step actions (..., T): the mean of each
    complete ``stride``-step window, window j being native steps j*stride .. j*stride+stride-1
    -> (..., T // stride). A trailing incomplete window is dropped: T+1 frames give
    J = T // stride + 1 latent frames at this stride, which need exactly J - 1 actions.

    Computed as first + mean(actions - first), so that when the actions are held for ``stride``
    steps (as the corpus and the planner act) it is the held action exactly, bit for bit.
    NumPy arrays or torch tensors, in their own dtype (pass float64 for float64 arithmetic).
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    n = native_actions.shape[-1] // stride
    windows = native_actions[..., : n * stride].reshape(tuple(native_actions.shape[:-1]) + (n, stride))
    first = windows[..., 0]
    return first + (windows - windows[..., :1]).mean(-1)
