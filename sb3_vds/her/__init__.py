"""The original HER's stabilisers (OpenAI baselines) as SB3 policies, and one-line agent configurations."""
