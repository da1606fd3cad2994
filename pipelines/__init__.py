"""Named pipeline configurations (TOML), installed as ``coinvision._pipelines``."""
