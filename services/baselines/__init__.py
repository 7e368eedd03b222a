"""The paper's baselines (Table II), one module each with its config beside it: `wls` (the Jacobian by
weighted least squares over recent motion, Lagneau et al. 2020), `fkm_mpc` (MPPI, `mppi`, on the learned
biLSTM forward model, Yan et al. 2020) and `sac` (Soft Actor-Critic, its shipped policies in models/). The
forward model itself is the estimator's (services/estimator/forward_models.py: `dlo train` fits it beside the
RBFN, on the same samples)."""
