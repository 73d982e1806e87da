"""The cavity's operating points: the paper's ("Latent MPPI", "Fixed kinetic-energy regulation")
as cost strings, and ours on decoded fields, as :class:`pdejepa.plan.operating_point.OperatingPoint` settings.

The two regulation weights are not given in the paper; they are chosen so that the cost spread
is O(lambda_T) (docs/planning.md). ``field-tracking``'s sigma was screened on seeds 100+ and
goals random:K with K < 100, disjoint from the reported ones.
"""

POINTS: dict[str, dict] = {
    "latent-tracking": dict(cost="latent:1"),
    "latent-reward": dict(cost="latent:0.05 + action:0.05"),
    "ke-reward": dict(cost="ke:1 + action:0.05"),
    "ke-tracking": dict(cost="ke:100 + action:0.05"),
    "ke-aperiodic": dict(cost="ke:1", temperature=0.004),
    "ke-regulate": dict(cost="ke:100", fixed=True, setpoint=0.232),
    "latent-regulate": dict(cost="latent:1@5 + action:0.01", fixed=True),
    "field-tracking": dict(cost="field:32", sigma=0.2),
    "field-reward": dict(cost="reward"),
    "field-regulate": dict(cost="field:16@5 + smooth:0.05", fixed=True),
}
