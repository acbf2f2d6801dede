"""The AERR agent, baselines, the evaluation loop and the CLI."""
