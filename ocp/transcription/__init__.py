"""How a problem becomes an NLP: the framework (:mod:`.nlp`), the graded first interval (:mod:`.grading`), and one
module per transcription (:mod:`.collocation`, :mod:`.shooting`); the methods' settings are :mod:`ocp.methods`."""
