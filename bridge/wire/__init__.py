"""The wire contract: key expressions, JSON field helpers, and the versioned codecs (``codecs``)."""
