"""kinetext.data.corpus: from source clips to the text-motion corpus (sentences, splits, compositions).

Its modules import each other top-level only, lowest first (tests/test_corpus_layout.py keeps it a DAG):
`tables` (reads the JSON tables in tables/), `measure`, `types`, `common`, `rules` (labels and fidelity rules),
`compose`, `phrases` (the phrase banks), `extra_phrases` (the extra bank and the held-out filters), `sentences`,
then the builders `bandai` and `cmu`.
"""
