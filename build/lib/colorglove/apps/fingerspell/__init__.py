"""ASL finger spelling: the live recognizer and the stage that builds its letter library."""
