"""The report's methods as plugins, registered through entry points like any third party's."""
