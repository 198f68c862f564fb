name: early_late
