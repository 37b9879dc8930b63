"""The dashboard: server-rendered pages and static assets (presentation only)."""
