# issue 16: a key written twice; PyYAML's safe_load silently kept the last (m0 = 300 kg)
name: duplicate_key
parameters:
  m0: {value: 247.7, uncertainty: 0.5, unit: kg}
  m0: {value: 300, uncertainty: 0.5, unit: kg}
