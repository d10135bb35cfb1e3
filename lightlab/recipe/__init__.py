"""Recipe YAML: schema, loading and validation (no Mitsuba, no rendering)."""
