"""The distiller (paper §3.1): each demonstration becomes a pack of evidence an agent can query without
being told what it means. Deterministic: the same demonstration and builder give the same bytes."""

BUILDER_VERSION = "encore-distiller/2"  # 2: every number in the API's terms, actions as act() commands
