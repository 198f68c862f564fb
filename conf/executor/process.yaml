kind: process
workers: 2
