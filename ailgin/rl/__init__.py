"""The RL learners (C8): SAC, TD3, D4PG, PPO and their networks, as pure init / update / act
functions. ``ailgin.agent`` puts one of them under the discriminator."""
