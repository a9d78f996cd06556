"""Instructor solution of Exercise 5.2 (the PPO clipped losses), written out in full."""
import torch


def clipped_surrogate_loss(log_probs, old_log_probs, advantages, clip_epsilon):
    ratio = torch.exp(log_probs - old_log_probs)
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip_epsilon, 1.0 + clip_epsilon) * advantages
    return -torch.min(unclipped, clipped).mean()


def clipped_value_loss(values, old_values, returns, clip_epsilon):
    clipped_values = old_values + torch.clamp(values - old_values, -clip_epsilon, clip_epsilon)
    return 0.5 * torch.max((values - returns) ** 2, (clipped_values - returns) ** 2).mean()
