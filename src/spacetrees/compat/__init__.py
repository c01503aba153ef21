"""Drop-in adapters behind other libraries' interfaces: :mod:`spacetrees.compat.trimesh`."""
