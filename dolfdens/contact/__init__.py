"""Penalty contact (docs/theory.md §5): lumen and outer-boundary self-contact, rigid plates."""
from dolfdens.contact.penalty import RigidPlate, SelfContact
from dolfdens.contact.surfaces import ContactSurface, contact_surface

__all__ = ["ContactSurface", "RigidPlate", "SelfContact", "contact_surface"]
