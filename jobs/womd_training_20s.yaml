# The whole training_20s split (1000 shards of 20 s scenarios) on a Ray cluster, straight
# from the WOMD bucket. Submit from the repository root:
#   ray job submit --address http://HEAD:8265 --working-dir . \
#       -- womd-prep job=womd_training_20s out=/mnt/womd_prep
# Inputs may be any pyarrow.fs URI; the output must be a folder every worker sees (a
# network filesystem, or a bucket mounted with gcsfuse / s3fs), because outputs are renamed
# into place whole. Override the dataset version or the bucket as needed.
stages: [windows, maps, cache, card]
overrides:
  - input=gs://waymo_open_dataset_motion_v_1_2_0/uncompressed/scenario/training_20s/training_20s.tfrecord-*
  - out=/mnt/womd_prep
  - executor=ray
  - executor.address=auto
  - executor.retries=3
  - card.dataset=womd_training_20s
  - progress=false
