# a list, not a mapping
# expect: <top level>: expected a mapping, got 'list'
- id: 1
- id: 2
