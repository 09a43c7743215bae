"""An example shokunin plug-in: one action, one condition and a tree that uses them."""
