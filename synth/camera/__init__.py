"""The camera stages, functions of arrays plus typed configs: sensor (EMVA 1288), ISP and PPN, and
the pipeline that chains them. They never call Mitsuba and never read a scene."""
