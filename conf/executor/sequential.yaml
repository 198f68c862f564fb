kind: sequential
workers: 1
