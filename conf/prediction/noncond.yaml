# The noncond CMP network's predictions under each proposal.
name: noncond
checkpoint: ???     # a CMP checkpoint trained with fusion=none
