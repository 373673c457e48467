# grid of this sweep (built-in default)
default:
  limits:
    scale:
    - 0.5
    - 0.75
    - 1.0
    - 1.5
    - 2.0
  kp:
    scale:
    - 0.5
    - 1.0
    - 2.0
