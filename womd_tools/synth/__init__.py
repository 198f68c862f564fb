"""The synthetic WOMD world: roads, reactive traffic, an AV with a planted cost."""
