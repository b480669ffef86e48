"""Everything Zenoh, by role: ``wire`` (keys, codecs), ``nodes`` (services), ``clients`` (ports),
``tools`` (demo, replay, supervision, benchmarks) and ``cli``.

The only package that imports zenoh. Importing ``bridge`` itself is cheap.
"""
