"""pdejepa: goal-agnostic control of PDEs with a joint-embedding world model.

Importing it registers each problem's gymnasium env (``gymnasium.make("pdejepa/NavierStokes2D-v0")``,
``"pdejepa/Transport1D-v0"``, ``"pdejepa/ReactionDiffusion1D-v0"``) by its entry point, without importing a simulator.
"""

__version__ = "0.1.0"


def _register_envs() -> None:
    try:
        import gymnasium
    except ImportError:  # the solvers and the training path need no gymnasium
        return
    from pdejepa.problem import PROBLEMS

    for problem in PROBLEMS.values():
        if problem.rl is not None and problem.rl.env_id not in gymnasium.registry:
            gymnasium.register(id=problem.rl.env_id, entry_point=problem.rl.entry_point)


_register_envs()
