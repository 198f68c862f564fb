# The logged futures (an upper bound).
name: oracle
checkpoint: null
