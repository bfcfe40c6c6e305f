"""x8jax's published no-wind results on the paper's protocol, for rows beside a scored
controller (`experiments.score`) and the leaderboard: each row as its dated record in
docs/results/ gives it (avg RMSE [rad], actuation fluctuation [rad/step] and out-of-bounds
episodes per reference set; None where the record does not give one). The paper's own rows are
`experiments.paper_values.NO_WIND`.
"""

from __future__ import annotations

# label -> (record, {refs: (rmse, fluct, n_out_of_bounds)})
NO_WIND_OURS = {
    "PID, the paper's gains": ("2026-12-13-pid.md", {
        "easy": (0.0233, 0.00038, None), "medium": (0.0618, 0.00094, None),
        "hard": (0.2027, 0.00167, None)}),
    "PPO `paper`, 5 seeds": ("2026-12-21-ppo-paper.md", {
        "easy": (0.0300, 0.0067, None), "medium": (0.0703, 0.0410, None),
        "hard": (0.1488, 0.0646, None)}),
    "SAC `fast` (ours), 5 seeds": ("2026-12-23-sac-fast.md", {
        "easy": (0.0327, 0.0071, None), "medium": (0.0634, 0.0495, None),
        "hard": (0.1096, 0.0751, None)}),
    "TD-MPC2 `fast` (ours), 5 seeds": ("paper-fast/README.md", {
        "easy": (0.0210, 0.0279, 0), "medium": (0.0539, 0.0247, 0),
        "hard": (0.0837, 0.0275, 0)}),
    "TD-MPC2 AVP `fast` (ours), 5 seeds": ("paper-fast/README.md", {
        "easy": (0.0292, 0.0296, 0), "medium": (0.0625, 0.0303, 0),
        "hard": (0.0982, 0.0310, 0)}),
    "LQR, gain-scheduled (ours)": ("2026-12-22-differentiable.md", {
        "easy": (0.0191, 0.00132, None), "medium": (0.0524, 0.01925, None),
        "hard": (0.1399, 0.00912, None)}),
    "APG, 786k steps, 5 seeds (ours)": ("2026-12-22-differentiable.md", {
        "easy": (0.0252, 0.00063, None), "medium": (0.0703, 0.00165, None),
        "hard": (0.1726, 0.00239, None)}),
}
