"""The method contract (config base, Agent protocol), the registry and shared loss math."""
