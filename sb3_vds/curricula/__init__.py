"""Goal curricula: the vec-env wrapper that sets each training episode's goal, the callback machinery that trains a
curriculum on the model's replay buffer, and the curricula themselves (uniform, VDS, MEGA/OMEGA).
"""
