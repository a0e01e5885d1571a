import os

# Rendering in tests is always off-screen, whatever the developer's machine has.
os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
