"""The scenario schema: every key of a scenario file, declared once with its unit, default and
range, validated once and passed on as typed objects."""
