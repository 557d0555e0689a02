# no document at all
# expect: <top level>: expected a mapping, got an empty document
# nothing here
