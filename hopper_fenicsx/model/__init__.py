"""The weak form: the problem's spaces and fields, named terms, boundary kinds, stress
transport, pruning."""
