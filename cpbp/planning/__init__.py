"""Planning: cost learning (max-ent IRL) over the features of behaviour proposals."""
