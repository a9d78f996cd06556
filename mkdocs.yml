# The course as a website: `pip install -e ".[docs]"`, then `mkdocs serve` (live, http://127.0.0.1:8000)
# or `mkdocs build --strict` (into site/; open site/index.html). tests/test_site.py builds it strictly.
site_name: edubiped
site_description: Physics-based character animation with deep reinforcement learning, on physics you can read
docs_dir: docs
site_dir: site
strict: true
# The navigation is not written here: mkdocs_hooks.py takes the chapters in the order of the table in
# docs/README.md (the one course order), then the exercises (docs/examples/) and the example scripts.
hooks:
  - mkdocs_hooks.py
# offline: the built site works from site/index.html in a browser, without a server and without a network:
# search (the offline plugin), the theme's fonts (font: false, the system's: no Google Fonts) and the
# equations (MathJax is copied into the site by mkdocs_hooks.py; tests/test_site_offline.py checks it all)
plugins:
  - search
  - offline
theme:
  name: material
  font: false
  features:
    - navigation.footer
    - navigation.top
    - search.highlight
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.arithmatex:
      generic: true
extra:
  # the offline plugin's Web Worker shim (search from file://), here rather than its CDN (the plugin
  # adds none when a polyfill's path names iframe-worker): the file is docs/javascripts/iframe-worker/
  polyfills:
    - javascripts/iframe-worker/shim.js
extra_javascript:
  - javascripts/mathjax.js
  - javascripts/mathjax/tex-mml-chtml.js  # copied in by mkdocs_hooks.py (MathJax 3, from the docs extra)
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
