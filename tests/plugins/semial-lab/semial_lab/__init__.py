"""Example semial plug-ins (docs/how-to/extend.md)."""
