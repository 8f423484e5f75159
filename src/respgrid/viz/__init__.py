"""Figures and images (matplotlib and Pillow are imported inside the functions that use them).

``import respgrid`` never imports matplotlib or Pillow; importing a module of this package
does not either, until one of its drawing functions is called.
"""
