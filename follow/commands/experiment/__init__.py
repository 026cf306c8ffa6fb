"""The commands of `follow experiment ...`: arguments, errors and output around the models in
experiments/ (which import nothing from follow/)."""
