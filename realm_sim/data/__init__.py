"""Data: the synthetic dyadic benchmark, its speech speaker, data set readers and the exact appropriate set."""
