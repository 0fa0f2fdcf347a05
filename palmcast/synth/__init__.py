"""The smoke world's recorder: scripted human videos written in EPIC-KITCHENS and FrankMocap formats.

Modules: ``vocabulary`` (tasks, EPIC classes), ``cameras`` (intrinsics, ego and
third-person views), ``script`` (hand and object motion per action), ``plan``
(a video's actions and idle time), ``record`` (rendering a video and its
per-frame truth), ``frankmocap`` (prediction pickles), ``epic`` (annotation
CSVs), ``truth`` (ground-truth layout), ``sheets`` (contact sheets) and
``dataset`` (the whole dataset, sharded by video). Import the modules
themselves; this file imports nothing.
"""
