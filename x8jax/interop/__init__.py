"""x8jax as other code expects it: `gymnasium_env` (Gymnasium environments, ``x8jax/Attitude-*-v0``),
`gymnax_env` (gymnax's `Environment` interface without gymnax) and the paper's published PyTorch
agents as our policies (`paper_checkpoints`, read without torch by `torch_checkpoint`)."""
