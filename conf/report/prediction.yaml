# Prediction metrics of CMP checkpoints (joint minADE / minFDE, Fig. 4 of the paper).
kind: prediction
checkpoints: ???    # a list of CMP checkpoints; each one's fusion is read from it
split: test         # test | val
batch_size: 32
