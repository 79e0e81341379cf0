"""Built-in meta-controllers. They register by entry point like any third-party plugin."""
