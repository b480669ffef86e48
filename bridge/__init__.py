"""Everything Zenoh: config, key expressions, wire codecs, the service nodes, and the CLI.

The only package that imports zenoh. Importing ``bridge`` itself is cheap.
"""
