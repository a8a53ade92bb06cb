"""The discriminator and what turns it into rewards: its network (C35-C41), training loss and
regularizers (C42, C45-C54) and the reward functions (C30, C31)."""
