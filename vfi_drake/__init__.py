"""vfi-drake: vector-field-inequality whole-body QP control on Drake."""
