# The cmp CMP network's predictions under each proposal.
name: cmp
checkpoint: ???     # a CMP checkpoint trained with fusion=early
