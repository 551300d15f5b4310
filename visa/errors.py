"""The renderer's own exception types (the application turns them into
user errors where they reach the user)."""


class VisaError(Exception):
    """Something the VISA model cannot accept."""


class ParamsetError(VisaError, ValueError):
    """A malformed parameter set or extension record (bad header, checksum,
    length or mode)."""


class TextureError(VisaError, ValueError):
    """A texture or height map the texture memory cannot take (missing,
    not a PNG, 0x0, too large for the memory)."""
