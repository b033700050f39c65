"""Networks: MLPs, critics, the Gaussian policy and the convex potentials of Q-DOT."""
