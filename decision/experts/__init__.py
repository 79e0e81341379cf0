"""Built-in experts. They register by entry point like any third-party plugin."""
