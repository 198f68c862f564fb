"""Conditional predictive behaviour planning: behaviour generation, the CMP network, IRL
cost learning, Lightning modules and the planner. May import ``womd_tools``; never the
reverse."""
