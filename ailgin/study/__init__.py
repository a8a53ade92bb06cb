"""The study: sweeps sampled from the paper's designs, the runner that executes them, and the
paper's analysis and report."""
