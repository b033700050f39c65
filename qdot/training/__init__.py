"""Training and evaluation: the compiled loop, MuJoCo evaluation, checkpoints, run directories."""
