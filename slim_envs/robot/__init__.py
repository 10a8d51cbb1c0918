"""The robot behind a small interface (``base.Robot``) and its one implementation, the Jaco arm."""
