"""The lean camera renderer: meshes (numpy), an OpenGL 3.3 renderer (moderngl, no Drake) and a
thin Drake ``RenderEngine`` over it (:mod:`hapticnav.render.engine`)."""
