"""The documentation pages, shipped in the wheel as package data (``jaxvib docs`` prints
where they are installed)."""
