"""Code that two or more services share: the bus, message schemas, key expressions, config."""
