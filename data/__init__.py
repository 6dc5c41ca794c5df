"""Data files shipped with jaxvib (installed as the package ``jaxvib.data``)."""
