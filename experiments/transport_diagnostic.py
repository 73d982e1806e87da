"""Does a transport world model read its actions, and see small states? From a few states of
seed 100's backstepping episode, the L2 probe of the predictor's rollout under three 12-step
action sequences (backstepping's own, zero, +10) beside the true norm; then the encoder's
distance from the zero state's latent for a state scaled down and up. Usage: python experiments/transport_diagnostic.py CKPT
(the checkpoint must hold probe-l2, fitted with --horizon 12)."""
import sys, numpy as np, torch
from pdejepa.problems.transport1d import solver as tp
from pdejepa.eval.registry import load_model
from pdejepa.plan.probe import LinearProbe
torch.set_num_threads(1)
ck = sys.argv[1]
model, ckpt = load_model(ck)
if model.config.stride != 1:  # its histories are consecutive frames and its actions per control step
    sys.exit(f"{ck} has latent stride {model.config.stride}: this diagnostic reads stride-1 models; "
             "python experiments/transport_variants.py growth reads any stride")
probe = LinearProbe.load(ckpt, "l2", model.checkpoint_id, model.config.latent_dim)
sim = tp.solver()
u0 = tp.gym_initial_states([100]).astype(float)
e = tp.rollout(u0, tp.backstepping_policy())
S, A = e.states[0], e.actions[0]  # (51,100), (50,)
K = model.config.history
def predict(t, future):
    hist = torch.tensor(S[max(0,t-K+1):t+1, :, None], dtype=torch.float32)
    z = model.encode(hist)[None]
    a_seen = torch.tensor(A[max(0,t-K+1):t], dtype=torch.float32)[None]
    zh, ah = model.pad_history(z, a_seen)
    with torch.no_grad():
        zp = model.rollout(zh, ah, torch.tensor(future, dtype=torch.float32)[None])
    return probe(zp)[0].numpy()
def true_l2(t, future):
    u = S[t].copy(); out=[]
    for h, a in enumerate(future):
        u = sim.step(u, np.float64(a), t+h); out.append(np.linalg.norm(u))
    return np.array(out)
for t in (0, 5, 10, 20):
    for name, fut in (("bs", A[t:t+12]), ("zero", np.zeros(12)), ("+10", np.full(12, 10.0))):
        fut = np.asarray(fut)
        if len(fut) < 12: continue
        print(t, name, "pred", predict(t, fut)[[0,4,9,11]].round(1), "true", true_l2(t, fut)[[0,4,9,11]].round(1))
# Does the encoder see small states? ||z(alpha u) - z(0)|| for seed 102's zero-action state after
# 10 steps, against the predictor's error (the first block's pred - true, in norm units).
u = tp.gym_initial_states([102]).astype(float)[0]
for h in range(10):
    u = sim.step(u, np.float64(0.0), h)
alphas = [0, 0.1, 0.25, 0.5, 1, 2, 4, 8]
with torch.no_grad():
    z = model.encode(torch.tensor(np.array([a * u for a in alphas])[:, :, None], dtype=torch.float32))
print(f"||u|| = {np.linalg.norm(u):.1f}; ||z(alpha u) - z(0)|| for alpha in {alphas[1:]}:",
      [round(float((z[i] - z[0]).norm()), 2) for i in range(1, len(alphas))])
