fusion:
  gate_reset_after: 0
