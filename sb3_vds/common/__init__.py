"""Building blocks shared by the curricula and the agent: replay-buffer batches, reward conventions, normalisation,
random streams, evaluation.
"""
