# API reference built from the docstrings: `mkdocs build --strict` (tests/test_docs.py runs it).
# No `nav`: every page under docs/ is included, in file order, with index.md first.
site_name: rfqd_jax
site_description: Reset-Free Quality-Diversity for a MuJoCo hexapod, in JAX
docs_dir: docs
site_dir: site
exclude_docs: |
  _ext/
theme:
  name: mkdocs
  navigation_depth: 3

# Links from a page to a file outside docs/ (../README.md, ../experiments/RESULTS.md) are
# reported at info level, not as warnings: mkdocs cannot tell them from missing pages, so
# tests/test_docs.py checks that every relative link names an existing file. Unresolved
# cross-references and missing objects of the reference stay warnings, which --strict fails.
validation:
  omitted_files: warn
  absolute_links: info
  unrecognized_links: info
  anchors: warn
  links:
    not_found: info
    absolute_links: info
    unrecognized_links: info
    anchors: warn

markdown_extensions:
  - admonition
  - toc:
      permalink: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # read the sources with griffe, never import them (no jax, no MuJoCo at build time)
            allow_inspection: false
            docstring_style: google
            docstring_options:
              ignore_init_summary: true
              # a Returns section is one description (its type from the annotation), not one item a line
              returns_multiple_items: false
            # :func:`x` roles as cross-references, reST simple tables as Markdown (docs/_ext)
            extensions:
              - docs/_ext/rst_markup.py:RstMarkup
            merge_init_into_class: true
            members_order: source
            filters: ["!^_"]
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_signature_annotations: false
            separate_signature: false
            heading_level: 2
            show_if_no_docstring: false
