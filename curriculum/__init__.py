"""curriculum: balance assistant, milestones, lessons, controllers and monitor (to come).

Depends on physics only; knows nothing of PPO.
"""
