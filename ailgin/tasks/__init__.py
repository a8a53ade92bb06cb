"""The paper's tasks (Gym MuJoCo, Adroit) and their demonstrations."""
