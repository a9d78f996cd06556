"""Instructor solution of Exercise 5.1 (GAE), written out in full."""
import torch


def compute_gae(rewards, values, next_values, terminated, segment_ends, gamma, lambd):
    deltas = rewards + gamma * next_values * (1.0 - terminated.float()) - values
    continues = 1.0 - segment_ends.float()
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = deltas[t] + gamma * lambd * continues[t] * running
        advantages[t] = running
    return advantages, advantages + values
