"""The one exception type ftm_jax raises for bad input.

Every message names where the bad value came from (a file, a finger, a field) and what was expected,
so the CLI can print it without a traceback.
"""

from __future__ import annotations


class FtmError(ValueError):
  """Bad input: a spec, a file or an argument that ftm_jax cannot use.

  Attributes:
    source: the file (or object) the value came from, or None.
    finger: the finger it concerns, or None.
    field: the field name, or None.
    message: what is wrong, without the file / finger / field prefix.
  """

  def __init__(self, message: str, *, source=None, finger=None, field=None):
    self.message = message
    self.source = None if source is None else str(source)
    self.finger = finger
    self.field = field
    where = []
    if self.source:
      where.append(self.source)
    if finger:
      where.append(f"finger '{finger}'")
    if field:
      where.append(f"field '{field}'")
    prefix = ": ".join([", ".join(where)]) + ": " if where else ""
    super().__init__(prefix + message)
