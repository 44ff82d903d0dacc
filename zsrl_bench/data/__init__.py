"""The data layer: ExORL-format episodes, loading, collection and relabeling."""
