"""Behaviour generation and cost features shared by the synthetic world and the planner."""
