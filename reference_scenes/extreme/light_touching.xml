<?xml version="1.0" encoding="utf-8"?>
<!-- Stiff case: a point light 1e-6 above a diffuse plane (irradiance 1e6 at its foot, the pixel centre at the image centre). -->
<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="10"/>
        <float name="near_clip" value="0.01"/>
        <float name="far_clip" value="10000.0"/>
        <transform name="to_world">
            <lookat origin="0, 1, 0" target="0, 0, 0" up="0, 0, -1"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="33"/><integer name="height" value="33"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="ground"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    <shape type="rectangle" id="plane">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="2"/>
            <translate y="0.0"/>
        </transform>
        <ref id="ground"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="0, 1e-6, 0"/>
        <rgb name="intensity" value="1e-06, 1e-06, 1e-06"/>
    </emitter>
</scene>
