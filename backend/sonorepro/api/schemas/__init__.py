"""Request and response bodies, named by use: ``XCreate``, ``XUpdate``, ``XPublic``, ``XsPublic{data, count}``."""
